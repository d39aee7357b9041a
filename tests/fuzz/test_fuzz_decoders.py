"""Fuzzing every bus decoder: random bytes, truncation, wrong version/type/dimension, NaN/inf.

Whatever arrives, a decoder either returns a valid message or raises `DecodeError` with a known
reason; never another exception, never a hang (hypothesis deadlines bound each example). The
short runs take a few hundred examples per decoder; ``-m long`` runs 100,000 inputs.
"""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest
from fuzz_inputs import REASONS, RID, Codec, codecs, mutated
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.fri.wire import DecodeError

CODECS = codecs()
IDS = [c.name for c in CODECS]
SHORT = settings(max_examples=300, deadline=timedelta(milliseconds=500), derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow])


def _finite_everywhere(value: object) -> None:
    """A decoded message has only finite floats (arrays and scalars)."""
    for name in getattr(value, "__slots__", ()) or getattr(value, "__dataclass_fields__", {}):
        v = getattr(value, name)
        if isinstance(v, np.ndarray):
            assert np.isfinite(v).all(), name
        elif isinstance(v, float):
            assert np.isfinite(v), name


def _check(codec: Codec, data: bytes, expected: str | None, *, strict: bool = True) -> str | None:
    """Decode ``data``; returns the rejection reason (None if it decoded)."""
    try:
        msg = (codec.decode if strict else codec.decode_any)(data)
    except DecodeError as err:
        assert err.reason in REASONS, err.reason
        assert str(err).startswith(err.reason + ": ") and len(str(err)) > len(err.reason) + 3
        if expected == "non_finite_or_value":
            assert err.reason in ("non_finite", "bad_value"), err
        elif expected is not None:
            assert err.reason == expected, err
        return err.reason
    assert expected is None, f"{codec.name}: accepted a message that must be rejected ({expected})"
    _finite_everywhere(msg if not isinstance(msg, tuple) else msg[0])
    return None


def test_valid_messages_decode():
    for c in CODECS:
        assert _check(c, c.valid, None) is None, c.name


@pytest.mark.parametrize("codec", CODECS, ids=IDS)
@SHORT
@given(data=st.binary(max_size=2048))
def test_random_bytes_are_rejected_with_a_reason(codec, data):
    assert _check(codec, data, None, strict=False) is not None


@pytest.mark.parametrize("codec", CODECS, ids=IDS)
@SHORT
@given(st.data())
def test_broken_messages_are_rejected_with_their_reason(codec, data):
    payload, expected = data.draw(mutated(codec))
    _check(codec, payload, expected)
    _check(codec, payload, expected if expected != "bad_robot" else None, strict=False)


@pytest.mark.parametrize("codec", CODECS, ids=IDS)
def test_every_truncation_is_rejected(codec):
    for k in range(len(codec.valid)):
        assert _check(codec, codec.valid[:k], None) in ("truncated", "bad_length"), (codec.name, k)


@pytest.mark.parametrize("codec", [c for c in CODECS if c.floats], ids=[c.name for c in CODECS if c.floats])
def test_nan_and_inf_at_every_float_are_rejected(codec):
    import struct

    for off in codec.floats:
        for bad in (float("nan"), float("inf"), float("-inf")):
            data = bytearray(codec.valid)
            struct.pack_into("<d", data, off, bad)
            assert _check(codec, bytes(data), "non_finite_or_value") is not None, (codec.name, off, bad)


def test_wrong_robot_is_rejected():
    import struct

    for c in CODECS:
        if c.name == "heartbeat":
            continue
        data = bytearray(c.valid)
        struct.pack_into("<I", data, 8, RID + 1)
        assert _check(c, bytes(data), "bad_robot") == "bad_robot"


@pytest.mark.long
@settings(max_examples=100_000, deadline=timedelta(milliseconds=500), derandomize=False,
          suppress_health_check=list(HealthCheck), database=None)
@given(st.data())
def test_long_100k_inputs_over_every_decoder(data):
    codec = data.draw(st.sampled_from(CODECS))
    if data.draw(st.booleans()):
        payload, expected = data.draw(mutated(codec))
        _check(codec, payload, expected)
    else:
        _check(codec, data.draw(st.binary(max_size=2048)), None, strict=False)
