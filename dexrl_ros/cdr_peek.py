"""A look into a serialised ``BioTacArray`` before it is decoded (no ROS): its size, ``seq`` and
header stamp, and the bytes that decide what the converter makes of it.

This is a **pre-filter only**. The one converter of sensor frames stays
:func:`dexrl_ros.frames.tactile`; the safety monitor uses this module to keep a flood of tactile
messages cheap (docs/faults.md, "Floods"):

- :data:`MAX_TACTILE_BYTES`: a message larger than any hand's frame is refused before it is
  decoded (decoding would allocate in proportion to it);
- :func:`peek_tactile` returns the frame counter, the stamp and a *key*: every byte of the message
  except the stamp and the seq. Two messages with the same key decode to the same fields apart
  from stamp and seq, and :func:`dexrl_ros.frames.tactile` copies those two through unchanged (a
  CDR uint64 is always a valid counter), so its result for one is its result for the other with
  that seq and stamp. :class:`ConvertMemo` keeps the converter's results of the last few keys: a
  flood that repeats one frame (whatever its counters) costs a dictionary look-up per message, not
  a decode. Every message is still judged (:class:`dexrl_ros.safety.SafetyJudge`), memo or not.

Only plain CDR (XCDR1, encapsulation 0x0000 big- or 0x0001 little-endian, what rmw_fastrtps
writes) is understood; anything else, or a header that does not parse, gives ``None`` and the
message takes the full decode.
"""

from __future__ import annotations

import collections
import dataclasses

#: the largest serialised BioTacArray the monitor decodes: a 4-finger frame is about 540 bytes;
#: this leaves room for long frame ids and finger names, and bounds what a decode can allocate
MAX_TACTILE_BYTES = 16384

_ENDIAN = {b"\x00\x01": "little", b"\x00\x00": "big"}


@dataclasses.dataclass(frozen=True)
class Peek:
    seq: int
    stamp_ns: int
    key: bytes
    seq_at: int  # byte offset of the seq in the message


def peek_tactile(raw: bytes) -> Peek | None:
    """seq, stamp and key of a serialised BioTacArray, or None when the bytes are not plain CDR
    with a well-formed header and seq (decode it fully then: the converter says what is wrong)."""
    order = _ENDIAN.get(bytes(raw[0:2]))
    if order is None or len(raw) < 16:
        return None
    # CDR data starts after the 4-byte encapsulation header; alignment counts from there.
    # std_msgs/Header: int32 sec (data 0), uint32 nanosec (4), string frame_id (uint32 length
    # incl. the NUL at 8, then the bytes); then uint64 seq, aligned to 8.
    sec = int.from_bytes(raw[4:8], order, signed=True)
    nsec = int.from_bytes(raw[8:12], order)
    n = int.from_bytes(raw[12:16], order)
    end = 12 + n  # data offset after the frame_id
    at = 4 + ((end + 7) & ~7)
    if n < 1 or at + 8 > len(raw) or raw[16 + n - 1] != 0:
        return None
    seq = int.from_bytes(raw[at:at + 8], order)
    key = bytes(raw[0:4]) + bytes(raw[12:at]) + bytes(raw[at + 8:])
    return Peek(seq, sec * 1_000_000_000 + nsec, key, at)


class ConvertMemo:
    """The converter's results (a :class:`dexrl_ros.frames.Tactile` or the
    :class:`dexrl_ros.frames.FrameError` it raised) of the last ``capacity`` keys, oldest-used
    dropped first (bounded memory)."""

    def __init__(self, capacity: int = 16):
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        self.capacity = int(capacity)
        self._items = collections.OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, key: bytes):
        item = self._items.get(key)
        if item is None:
            self.misses += 1
            return None
        self._items.move_to_end(key)
        self.hits += 1
        return item

    def put(self, key: bytes, result):
        self._items[key] = result
        self._items.move_to_end(key)
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)

    def __len__(self):
        return len(self._items)
