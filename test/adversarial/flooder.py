"""An attacker process for test/adversarial: floods ``tactile`` with one valid frame (seq 1, pdc
2100) as fast as it can, or at ``--rate`` messages per second, under the node name ``--name``.

Prints one JSON line when it starts publishing (``{"first_publish_wall": ...}``, after it has
matched ``--min-subscribers`` readers) and one at the end (``{"sent": n, "rate": r}``). Stops on
SIGTERM or after ``--seconds``."""

import argparse
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--name", default="attacker")
    ap.add_argument("--rate", type=float, default=0.0, help="messages per second; 0: as fast as possible")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--min-subscribers", type=int, default=1)
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    import rclpy
    from rclpy.node import Node

    from dexrl_msgs.msg import BioTac, BioTacArray
    from dexrl_ros.nodes import common

    rclpy.init()
    node = Node(args.name)
    pub = node.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
    names = ["index", "middle", "ring", "thumb"]
    msg = BioTacArray(seq=1, finger_names=names)
    fingers = []
    for n in names:
        b = BioTac(finger_name=n, pdc=2100, tdc=2500, tac=2048)
        b.pac = np.full(22, 2048, np.uint16)
        b.electrodes = np.full(19, 3000, np.uint16)
        fingers.append(b)
    msg.fingers = fingers
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    end = time.monotonic() + 30
    while not stop["now"] and pub.get_subscription_count() < args.min_subscribers and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    print(json.dumps({"first_publish_wall": time.time()}), flush=True)
    t0 = time.monotonic()
    end = t0 + args.seconds
    n = 0
    while not stop["now"] and time.monotonic() < end:
        if args.rate > 0:  # paced in bursts of 1 ms worth of messages
            due = int((time.monotonic() - t0) * args.rate) + 1
            if n >= due:
                time.sleep(0.001)
                continue
        pub.publish(msg)
        n += 1
        if n % 2000 == 0:
            rclpy.spin_once(node, timeout_sec=0)
    print(json.dumps({"sent": n, "rate": n / max(time.monotonic() - t0, 1e-9)}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
