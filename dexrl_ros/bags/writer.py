"""Writing episode bags: one rosbag2 bag (MCAP storage, chunk-compressed with zstd) per episode,
the layout ``ros2 bag record`` makes in Jazzy, written crash-safely.

Layout of a run folder::

    <output_dir>/<run>/
        episode_000012/                 finished episode: complete, readable
            metadata.yaml
            episode_000012.mcap
        .episode_000013.partial/        episode being written (or left by a crash: ignored)
            episode_000013/ ...

A bag is written into ``.episode_<id>.partial/episode_<id>/``; after ``close()`` has written the
MCAP summary and metadata.yaml, the inner folder is renamed atomically to ``<run>/episode_<id>``
and the ``.partial`` folder removed. A crash therefore loses at most the open episode.

Messages are written as raw CDR bytes (as a ``raw=True`` subscription delivers them). Custom types
are registered from their .msg text (:mod:`dexrl_ros.bags.types`), so every bag carries the
definitions it needs to be decoded without dexrl_msgs installed.

Each topic records its ``offered_qos_profiles`` in rosbag2 Jazzy's format
(:mod:`dexrl_ros.bags.qos`): the collector passes the QoS profiles it subscribes with, which are
the profiles the graph's publishers offer (dexrl_ros.nodes.common), so ``ros2 bag play`` and
``bag_replay`` publish ``policy`` and ``safety/status`` transient_local again.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from .qos import offered
from .types import msgdef

PARTIAL_PREFIX = "."
PARTIAL_SUFFIX = ".partial"


def episode_name(episode_id: int) -> str:
    return f"episode_{int(episode_id):06d}"


def partial_dir(run_dir: Path, episode_id: int) -> Path:
    return Path(run_dir) / f"{PARTIAL_PREFIX}{episode_name(episode_id)}{PARTIAL_SUFFIX}"


def is_partial(path: Path) -> bool:
    name = Path(path).name
    return name.startswith(PARTIAL_PREFIX) and name.endswith(PARTIAL_SUFFIX)


class BagWriter:
    """One rosbag2 bag in MCAP storage written through a temporary folder.

    ``topics`` maps topic name -> message type; further topics can be added with
    :meth:`add_topic`. Write with :meth:`write` (raw CDR bytes, timestamp in ns), finish with
    :meth:`close` (returns the final path) or drop with :meth:`abort`. ``qos`` maps topic name
    -> its QoS profile or list of profiles (rclpy ``QoSProfile``, rosbags ``Qos`` or a
    metadata.yaml-style mapping); a topic without one records ``offered_qos_profiles: []``.
    """

    def __init__(self, final_path, topics=None, compress=True, custom_data=None, qos=None):
        self.final_path = Path(final_path)
        if self.final_path.exists():
            raise FileExistsError(f"{self.final_path} exists already; not overwriting a finished bag")
        self.tmp_root = self.final_path.parent / f"{PARTIAL_PREFIX}{self.final_path.name}{PARTIAL_SUFFIX}"
        if self.tmp_root.exists():
            # left by a crash of an earlier collector: keep it (it may hold the head of an episode
            # the new bag does not have), renamed so that it stays a hidden .partial folder
            k = 1
            while (kept := self.tmp_root.with_name(f"{PARTIAL_PREFIX}{self.final_path.name}.crashed{k}"
                                                    f"{PARTIAL_SUFFIX}")).exists():
                k += 1
            os.replace(self.tmp_root, kept)
        self.tmp_root.mkdir(parents=True)
        self.tmp_path = self.tmp_root / self.final_path.name
        self._writer = Writer(self.tmp_path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for k, v in (custom_data or {}).items():
            self._writer.set_custom_data(str(k), str(v))
        self._writer.open()
        self._qos = {str(t): offered(p) for t, p in (qos or {}).items()}
        self.connections = {}
        self.counts = {}
        for topic, msgtype in (topics or {}).items():
            self.add_topic(topic, msgtype)
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, qos=None):
        if topic in self.connections:
            return self.connections[topic]
        if qos is not None:
            self._qos[topic] = offered(qos)
        text, rihs = msgdef(msgtype)
        conn = self._writer.add_connection(topic, msgtype, msgdef=text, rihs01=rihs,
                                           offered_qos_profiles=self._qos.get(topic, ()))
        self.connections[topic] = conn
        self.counts[topic] = 0
        return conn

    def set_custom_data(self, key: str, value) -> None:
        """A key/value pair for metadata.yaml's custom_data (any time before close)."""
        self._writer.set_custom_data(str(key), str(value))

    def write(self, topic: str, t_ns: int, data) -> None:
        """Write one serialized (CDR) message; ``topic`` must have been added."""
        self._writer.write(self.connections[topic], int(t_ns), data)
        self.counts[topic] += 1

    def close(self) -> Path:
        """Finish the bag (summary, metadata.yaml) and move it to its final path atomically."""
        if self.closed:
            return self.final_path
        self._writer.close()
        os.replace(self.tmp_path, self.final_path)
        shutil.rmtree(self.tmp_root, ignore_errors=True)
        self.closed = True
        return self.final_path

    def abort(self) -> None:
        """Drop the bag being written (nothing reaches the final path)."""
        if self.closed:
            return
        try:
            self._writer.abort()
        finally:
            shutil.rmtree(self.tmp_root, ignore_errors=True)
            self.closed = True


def write_bag(path, messages, topics, compress=True, storage="mcap", qos=None):
    """Write a whole bag at once: ``messages`` iterable of (topic, t_ns, cdr_bytes);
    ``topics`` {topic: msgtype}; ``qos`` {topic: profile(s)} as for :class:`BagWriter`.
    storage "mcap" (crash-safe via :class:`BagWriter`) or "sqlite3" (plain rosbags writer, for
    tests and old-style bags)."""
    if storage == "mcap":
        w = BagWriter(path, topics, compress=compress, qos=qos)
        try:
            for topic, t, data in messages:
                w.write(topic, t, data)
        except BaseException:
            w.abort()
            raise
        return w.close()
    if storage != "sqlite3":
        raise ValueError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
    path = Path(path)
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {}
        for topic, msgtype in topics.items():
            text, rihs = msgdef(msgtype)
            conns[topic] = w.add_connection(topic, msgtype, msgdef=text, rihs01=rihs,
                                            offered_qos_profiles=offered((qos or {}).get(topic)))
        for topic, t, data in messages:
            w.write(conns[topic], int(t), data)
    return path
