"""Every dexrl_msgs message and service round-trips through rclpy's CDR serialisation with
non-default values in every field."""

import array
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

import dexrl_msgs.msg as M
import dexrl_msgs.srv as S

ROOT = Path(__file__).resolve().parent.parent
MSG_NAMES = sorted(p.stem for p in (ROOT / "msg_defs/msg").glob("*.msg"))
SRV_NAMES = sorted(p.stem for p in (ROOT / "msg_defs/srv").glob("*.srv"))


def _fill(msg, rng, depth=0):
    """Set every field of msg to a non-default value, recursively."""
    for name, typ in msg.get_fields_and_field_types().items():
        cur = getattr(msg, name)
        if typ == "string":
            setattr(msg, name, f"{name}-{rng.integers(1000)}")
        elif typ == "boolean":
            setattr(msg, name, True)
        elif typ in ("float64", "double", "float"):
            setattr(msg, name, float(rng.normal()))
        elif typ in ("uint8", "octet"):
            setattr(msg, name, int(rng.integers(1, 255)))
        elif typ in ("uint16", "uint32", "uint64", "int32", "int64"):
            setattr(msg, name, int(rng.integers(1, 4095)))
        elif typ.startswith("uint16[") or typ.startswith("sequence<uint16"):
            n = len(cur) if typ.startswith("uint16[") else 5
            setattr(msg, name, rng.integers(0, 4096, size=n).astype(np.uint16))
        elif typ.startswith("uint32[") or typ.startswith("sequence<uint32"):
            setattr(msg, name, [int(x) for x in rng.integers(1, 9, size=3)])
        elif typ.startswith("double[") or typ.startswith("sequence<double"):
            n = len(cur) if typ.startswith("double[") else 4
            setattr(msg, name, rng.normal(size=n))
        elif typ == "sequence<boolean>":
            setattr(msg, name, [True, False, True])
        elif typ == "sequence<string>":
            setattr(msg, name, ["index", "thumb"])
        elif typ.startswith("sequence<"):
            sub_cls = _nested_class(msg, name)
            items = []
            for _ in range(2):
                item = sub_cls()
                _fill(item, rng, depth + 1)
                items.append(item)
            setattr(msg, name, items)
        elif hasattr(cur, "get_fields_and_field_types"):
            _fill(cur, rng, depth + 1)
        else:
            raise AssertionError(f"field {name} of type {typ} is not covered by the test")
    return msg


def _nested_class(msg, field):
    idx = list(msg.get_fields_and_field_types()).index(field)
    slot = msg.SLOT_TYPES[idx]
    value_type = slot.value_type
    module = __import__(".".join(value_type.namespaces), fromlist=[value_type.name])
    return getattr(module, value_type.name)


def _equal(a, b):
    if hasattr(a, "get_fields_and_field_types"):
        return all(_equal(getattr(a, f), getattr(b, f)) for f in a.get_fields_and_field_types())
    if isinstance(a, (list, tuple)) and a and hasattr(a[0], "get_fields_and_field_types"):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, (np.ndarray, array.array, list, tuple)):
        return np.array_equal(np.asarray(a), np.asarray(b))
    return a == b


@pytest.mark.parametrize("name", MSG_NAMES)
def test_message_round_trip(name):
    cls = getattr(M, name)
    msg = _fill(cls(), np.random.default_rng(len(name)))
    data = serialize_message(msg)
    back = deserialize_message(data, cls)
    assert _equal(msg, back)
    assert not _equal(cls(), back), "filled message should differ from a default one"


@pytest.mark.parametrize("name", SRV_NAMES)
def test_service_round_trip(name):
    cls = getattr(S, name)
    for part in (cls.Request, cls.Response):
        msg = _fill(part(), np.random.default_rng(7))
        assert _equal(msg, deserialize_message(serialize_message(msg), part))


def test_biotac_fixed_sizes():
    bt = M.BioTac()
    assert len(bt.pac) == 22
    assert len(bt.electrodes) == 19
    # rclpy 7.1.6 does not enforce array lengths or integer ranges on assignment (nor when
    # serialising): receivers validate themselves (the safety monitor and the executor do).


def test_all_messages_listed_in_cmake():
    cmake = (ROOT / "msg_defs/CMakeLists.txt").read_text()
    for name in MSG_NAMES:
        assert f'"msg/{name}.msg"' in cmake
    for name in SRV_NAMES:
        assert f'"srv/{name}.srv"' in cmake
