"""Reading bags: rosbag2 folders (MCAP or sqlite3 storage), bare .mcap / .db3 files, and run
folders holding many episode bags. Plain Python (rosbags + mcap), no rclpy.

Problems are never tracebacks: they are collected in a :class:`Report` as one-line warnings
naming the file and what is wrong, and counted; readable data is still returned.

- A truncated .mcap (crash while writing: no summary, no footer) is read record by record: every
  complete chunk is used, the rest is reported ("truncated at byte N").
- Hidden ``.<name>.partial`` folders (episodes being written or left by a crash of the collector)
  are skipped and reported.
- Types are decoded from the definitions stored in the bag; types without a stored definition
  fall back to ROS 2 Jazzy + dexrl_msgs; a type known to neither is reported and its messages are
  skipped (as are messages that fail to decode).
"""

from __future__ import annotations

import collections
import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from rosbags.typesys import Stores, get_typestore, get_types_from_idl, get_types_from_msg

from .types import typestore as default_typestore
from .writer import is_partial


class BagError(Exception):
    """A bag cannot be read at all (the message names the file and the problem)."""


@dataclass
class Report:
    """Warnings (one line each, naming the file) and counters of dropped data, by reason."""

    warnings: list = field(default_factory=list)
    dropped: collections.Counter = field(default_factory=collections.Counter)
    skipped: list = field(default_factory=list)  # paths not read (partial folders, unreadable)

    def warn(self, path, text):
        line = f"{path}: {text}"
        if line not in self.warnings:
            self.warnings.append(line)

    def drop(self, reason, n=1):
        if n:
            self.dropped[reason] += n

    def merge(self, other: "Report"):
        for w in other.warnings:
            if w not in self.warnings:
                self.warnings.append(w)
        self.dropped.update(other.dropped)
        self.skipped.extend(other.skipped)


@dataclass
class Record:
    topic: str
    msgtype: str
    t_ns: int  # bag (receive) time
    data: bytes  # CDR
    msg: object = None  # decoded message (rosbags dataclass) if requested


@dataclass
class TopicInfo:
    msgtype: str
    count: int
    qos: list = field(default_factory=list)  # offered_qos_profiles recorded (rosbags Qos), if any


# ---------------------------------------------------------------------------------------------
# finding bags
# ---------------------------------------------------------------------------------------------
def _storage_files(folder: Path):
    return sorted(list(folder.glob("*.mcap")) + list(folder.glob("*.db3")))


def find_bags(path, report: Report | None = None, _top=True) -> list[Path]:
    """The bags under ``path``: a bag folder, a bare .mcap/.db3 file, or a folder (run folder,
    folder of runs) searched recursively. Partial folders are skipped and reported."""
    report = report if report is not None else Report()
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or folder")
    if path.is_file():
        if path.suffix not in (".mcap", ".db3"):
            raise BagError(f"{path}: not a bag (expected a rosbag2 folder, a .mcap or a .db3 file)")
        return [path]
    if is_partial(path):
        report.warn(path, "episode still being written or left by a crash (.partial): ignored")
        report.skipped.append(path)
        return []
    if (path / "metadata.yaml").is_file():
        return [path]
    files = _storage_files(path)
    if files:  # storage files without metadata.yaml: read them as bare files
        report.warn(path, "no metadata.yaml; reading its storage files directly")
        return files
    bags = []
    for sub in sorted(p for p in path.iterdir() if p.is_dir()):
        if is_partial(sub):
            report.warn(sub, "episode still being written or left by a crash (.partial): ignored")
            report.skipped.append(sub)
        elif not sub.name.startswith("."):
            bags.extend(find_bags(sub, report, _top=False))
    if not bags and not report.skipped and _top:
        raise BagError(f"{path}: no bags found (no metadata.yaml, .mcap or .db3 in it or below)")
    return bags


# ---------------------------------------------------------------------------------------------
# types
# ---------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=256)
def _types_from_def(fmt: str, text: str, msgtype: str) -> dict:
    """Parsed type definitions (cached: every episode bag of a run carries the same text)."""
    if not text:
        return {}
    if fmt in ("ros2idl", "IDL"):
        sep = "=" * 80 + "\n"
        out = {}
        if text.startswith(f"{sep}IDL: "):
            for part in text.split(sep)[1:]:
                _, idl = part.split("\n", 1)
                out.update(get_types_from_idl(idl))
        else:
            out.update(get_types_from_idl(text))
        return out
    return get_types_from_msg(text, msgtype)


class _TypeResolver:
    """A per-bag typestore: the bag's own definitions, completed by the default types (ROS 2
    Jazzy + dexrl_msgs) for types stored without a definition."""

    def __init__(self, path, report):
        self.path, self.report = path, report
        self.store = get_typestore(Stores.EMPTY)
        self.wanted = set()
        self.defs = {}
        self.bad = set()

    def add(self, msgtype, fmt, text):
        self.wanted.add(msgtype)
        if msgtype in self.defs or not text:
            return
        try:
            types = _types_from_def(fmt, text, msgtype)
        except Exception as exc:
            self.report.warn(self.path, f"type {msgtype}: stored definition unreadable ({exc}); trying known types")
            return
        for k, v in types.items():
            self.defs.setdefault(k, v)

    def finalize(self):
        try:
            self.store.register(self.defs)
        except Exception as exc:
            self.report.warn(self.path, f"stored type definitions conflict ({exc}); using known types")
            self.store = get_typestore(Stores.EMPTY)
            self.defs = {}
        dflt = default_typestore()
        missing = [t for t in self.wanted if t not in self.store.fielddefs]
        if any(t in dflt.fielddefs for t in missing):
            self.store.register({k: v for k, v in dflt.fielddefs.items() if k not in self.store.fielddefs})
        self.bad = {t for t in self.wanted if t not in self.store.fielddefs}

    def decode(self, data, msgtype):
        return self.store.deserialize_cdr(data, msgtype)


# ---------------------------------------------------------------------------------------------
# one bag
# ---------------------------------------------------------------------------------------------
class Bag:
    """One bag (folder, .mcap or .db3), opened on construction; iterate with :meth:`records`.

    A bag that rosbags cannot open because its .mcap is truncated is read by salvage (complete
    chunks only) with a warning; any other unreadable bag raises :class:`BagError`.
    """

    def __init__(self, path, report: Report | None = None):
        self.path = Path(path)
        self.report = report if report is not None else Report()
        self.salvaged = False
        self.storage = "sqlite3" if self._is_sqlite() else "mcap"
        self.custom_data = {}
        self.topics: dict[str, TopicInfo] = {}
        self._types = _TypeResolver(self.path, self.report)
        self._rosbags = None
        self._salvage = None
        self._open()

    def _is_sqlite(self):
        if self.path.is_file():
            return self.path.suffix == ".db3"
        return any(p.suffix == ".db3" for p in self.path.iterdir()) and not any(
            p.suffix == ".mcap" for p in self.path.iterdir())

    def _open(self):
        from rosbags.rosbag2 import Reader

        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as exc:
            if self.storage == "mcap":
                self._open_salvage(exc)
                return
            raise BagError(f"{self.path}: cannot open {self.storage} bag: {exc}") from None
        self._rosbags = reader
        try:
            meta = getattr(getattr(reader, "storage", None), "metadata", None)
            self.custom_data = dict(getattr(meta, "custom", None) or {})
        except Exception:
            self.custom_data = {}
        for c in reader.connections:
            fmt = c.msgdef.format.name if hasattr(c.msgdef, "format") else ""
            self._types.add(c.msgtype, "ros2idl" if fmt == "IDL" else "ros2msg", c.msgdef.data if fmt != "NONE" else "")
            info = self.topics.setdefault(c.topic, TopicInfo(c.msgtype, 0))
            info.count += c.msgcount
            info.qos.extend(getattr(c.ext, "offered_qos_profiles", None) or ())
        self._connections = list(reader.connections)
        self._check_types()

    def _check_types(self):
        self._types.finalize()
        for topic, info in self.topics.items():
            if info.msgtype in self._types.bad:
                self.report.warn(self.path, f"topic {topic}: unknown message type {info.msgtype} (no "
                                            f"definition in the bag, not a known type); its {info.count} "
                                            "message(s) are skipped")

    # -- salvage of a truncated .mcap --------------------------------------------------------------
    def _mcap_files(self):
        if self.path.is_file():
            return [self.path]
        return sorted(self.path.glob("*.mcap"))

    def _open_salvage(self, first_error):
        files = self._mcap_files()
        if not files:
            raise BagError(f"{self.path}: cannot open bag: {first_error}") from None
        self.salvaged = True
        self._salvage = []
        for f in files:
            self._salvage.append(self._salvage_file(f, first_error))
        self._check_types()

    def _salvage_file(self, f: Path, first_error):
        from mcap.records import Channel, Message, Schema
        from mcap.stream_reader import StreamReader

        schemas, channels, messages = {}, {}, []
        size = f.stat().st_size
        err = None
        with f.open("rb") as fh:
            try:
                for rec in StreamReader(fh, validate_crcs=True).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        messages.append((rec.log_time, rec.channel_id, rec.data))
            except Exception as exc:  # truncated / corrupt: keep what was complete
                err = exc
        if err is not None and not (schemas or channels or messages):
            if type(err).__name__ == "EndOfFile":
                raise BagError(f"{f}: truncated before its first complete chunk ({size} bytes; a crash while "
                               "writing?): nothing to read")
            raise BagError(f"{f}: not a readable MCAP file ({type(err).__name__}: {err})")
        if err is None:
            self.report.warn(f, f"rosbags could not open it ({first_error}); read record by record")
        else:
            self.report.warn(f, f"truncated or corrupt .mcap (file size {size} bytes; rosbags: "
                                f"{first_error}; stream: {type(err).__name__} {err}): using the "
                                f"{len(messages)} message(s) of its complete chunks, the rest is lost")
            self.report.drop("truncated_file")
        conns = {}
        for cid, ch in channels.items():
            sch = schemas.get(ch.schema_id)
            msgtype = sch.name if sch else ""
            if sch:
                self._types.add(msgtype, sch.encoding, sch.data.decode("utf-8", "replace"))
            else:
                self._types.wanted.add(msgtype)
            conns[cid] = (ch.topic, msgtype)
        counts = collections.Counter(c for _, c, _ in messages)
        for cid, (topic, msgtype) in conns.items():
            info = self.topics.setdefault(topic, TopicInfo(msgtype, 0))
            info.count += counts.get(cid, 0)
        orphans = sum(n for c, n in counts.items() if c not in conns)
        if orphans:
            self.report.warn(f, f"{orphans} message(s) on unknown channels skipped")
        messages.sort(key=lambda m: m[0])
        return conns, messages

    # -- reading ---------------------------------------------------------------------------------
    def records(self, topics=None, decode=True) -> Iterator[Record]:
        """Messages in time order; ``topics`` restricts to those names. Undecodable messages are
        counted (report.dropped['undecodable']) and skipped."""
        want = None if topics is None else set(topics)
        if self._rosbags is not None:
            conns = [c for c in self._connections if want is None or c.topic in want]
            if not conns:
                return
            try:
                for c, t, data in self._rosbags.messages(connections=conns):
                    rec = self._record(c.topic, c.msgtype, t, data, decode)
                    if rec is not None:
                        yield rec
            except Exception as exc:
                self.report.warn(self.path, f"read error ({exc}); stopped reading this bag there")
                self.report.drop("read_error")
            return
        for conns, messages in self._salvage:
            for t, cid, data in messages:
                if cid not in conns:
                    continue
                topic, msgtype = conns[cid]
                if want is not None and topic not in want:
                    continue
                rec = self._record(topic, msgtype, t, data, decode)
                if rec is not None:
                    yield rec

    def _record(self, topic, msgtype, t, data, decode):
        if msgtype in self._types.bad:
            self.report.drop("unknown_type")
            return None
        rec = Record(topic, msgtype, int(t), bytes(data))
        if decode:
            try:
                rec.msg = self._types.decode(rec.data, msgtype)
            except Exception as exc:
                self.report.warn(self.path, f"topic {topic}: message(s) of type {msgtype} do not decode ({exc})")
                self.report.drop("undecodable")
                return None
        return rec

    def close(self):
        if self._rosbags is not None:
            try:
                self._rosbags.close()
            except Exception:
                pass
            self._rosbags = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def open_bags(path_or_paths, report: Report | None = None) -> list[Bag]:
    """Open every bag under the given path(s). Bags that cannot be opened at all are reported
    and skipped (unless none at all can be read: then BagError)."""
    report = report if report is not None else Report()
    paths = [path_or_paths] if isinstance(path_or_paths, (str, Path)) else list(path_or_paths)
    bags, errors = [], []
    for p in paths:
        for b in find_bags(p, report):
            try:
                bags.append(Bag(b, report))
            except BagError as exc:
                errors.append(str(exc))
                report.warnings.append(str(exc))
                report.skipped.append(b)
    if not bags and errors:
        raise BagError(errors[0] if len(errors) == 1 else "; ".join(errors))
    return bags
