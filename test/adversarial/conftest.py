"""test/adversarial: the rig (rig.py) and one DDS domain per test module (``_ctx``)."""

import os
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # rig
sys.path.insert(0, str(HERE.parent))  # graph_util


@pytest.fixture(scope="module")
def _ctx():
    """An rclpy context on a domain leased for this module alone (a graph of another module must
    never share it), and the environment for the module's node processes."""
    import rclpy
    from rclpy.context import Context

    from dexrl_ros.faults.domain import DomainLease

    lease = DomainLease()
    old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ["ROS_DOMAIN_ID"] = str(lease.domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ctx = Context()
    rclpy.init(context=ctx, domain_id=lease.domain)
    yield ctx, dict(os.environ, PYTHONUNBUFFERED="1")
    ctx.try_shutdown()
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    lease.release()
