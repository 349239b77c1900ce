"""Round trips and hostile-input property tests for mmt.transport.messages."""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mmt.core.errors import MessageError
from mmt.transport import messages as messages_mod
from mmt.transport.messages import (
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    EnvironmentEstimate,
    Heartbeat,
    Hello,
    Message,
    PoseCommand,
    TdpaCommand,
    TdpaReply,
    Telemetry,
    WaveCommand,
    WaveReply,
    decode,
    encode,
)


def _pose(**kw: Any) -> PoseCommand:
    base: dict[str, Any] = dict(
        seq=3,
        tick=7,
        t_s=0.007,
        p_W_tip_m=[0.4, -0.1, 0.3],
        quat_W_tool_wxyz=[0.0, 1.0, 0.0, 0.0],
        v_W_tip_m_per_s=[0.01, 0.0, -0.02],
        omega_W_rad_per_s=[0.0, 0.1, 0.0],
    )
    base.update(kw)
    return PoseCommand(**base)


def _est(**kw: Any) -> EnvironmentEstimate:
    base: dict[str, Any] = dict(
        seq=1,
        tick=9,
        t_s=0.009,
        model=[0, 1, 2],
        theta_kv=[[10000.0, 200.0]] * 3,
        theta_hc=[[math.log(3000.0), 1 / 30, 1.3]] * 3,
        contact=[False, True, True],
        origin_m=[0.0, 0.1, 0.2],
        direction=[0, 1, -1],
    )
    base.update(kw)
    return EnvironmentEstimate(**base)


SAMPLES: list[Message] = [
    _pose(),
    _pose(f_operator_N=[1.0, 2.0, 3.0], tau_operator_Nm=[0.0, 0.0, 0.1]),
    _pose(ve_contact=[False, False, True], f_rendered_N=[0.0, 0.0, 8.5]),
    _est(),
    _est(f_measured_N=[0.0, 0.0, 5.0], tau_measured_Nm=[0.0, 0.0, 0.0]),
    _est(confirmed=[False, False, True]),
    Heartbeat(seq=1, tick=2, t_s=0.002, role="slave"),
    Hello("master", "steel_plate", SCHEMA_VERSION, "mmt", 42, "lockstep", "ab12"),
    Telemetry(seq=0, tick=0, t_s=0.0, role="master", state="running", late_ticks=3),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg: Message) -> None:
    data = encode(msg)
    assert len(data) < 400
    back = decode(data)
    assert back == msg
    assert type(back) is type(msg)


def test_arrays_are_readonly_float64() -> None:
    m = decode(encode(_pose()))
    assert isinstance(m, PoseCommand)
    assert m.p_W_tip_m.dtype == np.float64
    with pytest.raises(ValueError):
        m.p_W_tip_m[0] = 1.0
    e = decode(encode(_est()))
    assert isinstance(e, EnvironmentEstimate)
    assert e.model.dtype == np.int8 and e.theta_kv.shape == (3, 2) and e.contact.dtype == bool


def _raw(msg: Message) -> list[Any]:
    out = msgpack.unpackb(encode(msg), raw=False)
    assert isinstance(out, list)
    return out


def _pack(obj: Any) -> bytes:
    return bytes(msgpack.packb(obj, use_bin_type=True))


@pytest.mark.parametrize(
    ("msg", "field", "value", "reason"),
    [
        (_pose(), 4, [1.0, 1.0, 0.0, 0.0], "norm"),
        (_pose(), 3, [float("nan"), 0.0, 0.0], "finite"),
        (_pose(), 3, [float("inf"), 0.0, 0.0], "finite"),
        (_pose(), 3, [1e6, 0.0, 0.0], "magnitude"),
        (_pose(), 3, [0.0, 0.0], "list of 3"),
        (_pose(), 0, -1, "range"),
        (_pose(), 10, [0.0, float("nan"), 0.0], "finite"),
        (_pose(), 10, [0.0, 0.0, 1e9], "magnitude"),
        (_pose(), 0, True, "int"),
        (_pose(), 2, "x", "number"),
        (_est(), 3, [0, 1, 3], "model"),
        (_est(), 8, [0, 2, 1], "direction"),
        (_est(), 4, [-1.0, 1.0, -5.0, 0.0, 1.0, 1.0], "negative"),
        (_est(), 5, [0.0, 0.0, 1.3, 1.0, 0.0, 1.3, 8.0, 0.0, 9.0], "n outside"),
        (_est(), 5, [0.0, 0.0, 1.3, 1.0, 0.0, 1.3, 8.0, -1.0, 1.3], "B/K"),
        (_est(), 6, [0, 1, 1], "bools"),
        (_est(), 13, [False, True], "confirmed"),
        (_est(), 13, [True, False, False], "without contact"),
        (Heartbeat(1, 1, 0.0, "slave"), 3, "rogue", "role"),
        (SAMPLES[7], 5, "fast", "clock"),
    ],
)
def test_bad_fields(msg: Message, field: int, value: Any, reason: str) -> None:
    raw = _raw(msg)
    raw[2][field] = value
    with pytest.raises(MessageError, match=reason):
        decode(_pack(raw))


def test_unselected_model_parameters_only_bounded() -> None:
    # axis 0 has model 0: a negative KV K there is tolerated (not used by the master)
    decode(encode(_est(theta_kv=[[-5.0, 0.0], [1.0, 1.0], [1.0, 1.0]])))


def test_envelope_errors() -> None:
    raw = _raw(_pose())
    for bad, reason in [
        ([raw[0], SCHEMA_VERSION + 1, raw[2]], "schema"),
        ([raw[0], float(SCHEMA_VERSION), raw[2]], "schema"),
        (["Nope", SCHEMA_VERSION, raw[2]], "unknown"),
        ([raw[0], SCHEMA_VERSION, raw[2][:-1]], "fields"),
        ({"a": 1}, "envelope"),
    ]:
        with pytest.raises(MessageError, match=reason):
            decode(_pack(bad))
    with pytest.raises(MessageError, match="bytes >"):
        decode(b"\x00" * (MAX_MESSAGE_BYTES + 1))
    with pytest.raises(MessageError, match="malformed"):
        decode(b"\xc1")
    with pytest.raises(MessageError, match="malformed"):
        decode(encode(_pose()) + b"\x00")  # trailing data
    with pytest.raises(MessageError):
        decode("text")  # type: ignore[arg-type]


def test_encode_refuses_oversize() -> None:
    h = Hello("master", "x" * 5000, 1, "mmt", 1, "lockstep")
    with pytest.raises(MessageError):
        encode(h)


def _only_message_error(data: bytes) -> None:
    try:
        decode(data)
    except MessageError:
        pass


PROP = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@PROP
@given(st.binary(max_size=600))
def test_random_bytes(data: bytes) -> None:
    _only_message_error(data)


_leaf = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**64), max_value=2**64 - 1)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20)
    | st.binary(max_size=20)
)
_structures = st.recursive(
    _leaf,
    lambda ch: st.lists(ch, max_size=8) | st.dictionaries(st.text(max_size=5), ch, max_size=4),
    max_leaves=40,
)


@PROP
@given(_structures)
def test_random_structures(obj: Any) -> None:
    try:
        data = _pack(obj)
    except (OverflowError, ValueError):
        return
    _only_message_error(data)


@PROP
@given(st.sampled_from(SAMPLES), st.data())
def test_mutated_valid_messages(msg: Message, data: st.DataObject) -> None:
    raw = _raw(msg)
    fields = raw[2]
    i = data.draw(st.integers(0, len(fields) - 1))
    mutation = data.draw(
        st.sampled_from(["leaf", "nan", "inf", "drop", "replace_elem", "tag", "schema"])
    )
    if mutation == "leaf":
        fields[i] = data.draw(_structures)
    elif mutation in ("nan", "inf"):
        v = float("nan") if mutation == "nan" else -float("inf")
        if isinstance(fields[i], list) and fields[i]:
            fields[i][data.draw(st.integers(0, len(fields[i]) - 1))] = v
        else:
            fields[i] = v
    elif mutation == "drop":
        del fields[i]
    elif mutation == "replace_elem" and isinstance(fields[i], list) and fields[i]:
        fields[i][0] = data.draw(_leaf)
    elif mutation == "tag":
        raw[0] = data.draw(st.sampled_from(["PoseCommand", "EnvironmentEstimate", "Hello", "X"]))
    elif mutation == "schema":
        raw[1] = data.draw(_leaf)
    try:
        packed = _pack(raw)
    except (OverflowError, ValueError):
        return
    try:
        out = decode(packed)
    except MessageError:
        return
    # accepted: must still satisfy the invariants
    for f in dataclasses.fields(out):
        v = getattr(out, f.name)
        if isinstance(v, np.ndarray) and v.dtype.kind == "f":
            assert np.all(np.isfinite(v))
        if isinstance(v, float):
            assert math.isfinite(v)


@PROP
@given(st.binary(min_size=1, max_size=8), st.integers(0, 300))
def test_byte_flips(noise: bytes, pos: int) -> None:
    data = bytearray(encode(SAMPLES[2]))
    for j, b in enumerate(noise):
        data[(pos + j) % len(data)] ^= b
    _only_message_error(bytes(data))


# ----------------------------------------------------------------- passivity schemes (issue 14)

_POSE6 = dict(
    p_W_tip_m=[0.4, -0.1, 0.3],
    quat_W_tool_wxyz=[0.0, 1.0, 0.0, 0.0],
    v_W_tip_m_per_s=[0.01, 0.0, -0.02],
    omega_W_rad_per_s=[0.0, 0.1, 0.0],
)
WAVE_CMD = WaveCommand(
    seq=1, tick=2, t_s=0.002, **_POSE6, u_wave=[0.1, 0.0, -0.3], u_integral=[1e-3, 0.0, -2e-2]
)
WAVE_REPLY = WaveReply(
    seq=1, tick=2, t_s=0.002, v_wave=[0.0, 0.0, 0.7], v_integral=[0.0, 0.0, 0.5],
    p_W_tip_m=[0.4, -0.1, 0.3], quat_W_tool_wxyz=[0.0, 1.0, 0.0, 0.0],
)  # fmt: skip
TDPA_CMD = TdpaCommand(seq=4, tick=5, t_s=0.005, **_POSE6, energy_in_J=[0.0, 0.01, 2.5])
TDPA_REPLY = TdpaReply(
    seq=4, tick=5, t_s=0.005, f_measured_N=[0.0, 0.0, 9.5], energy_in_J=[0.0, 0.0, 1.25],
    p_W_tip_m=[0.4, -0.1, 0.3], quat_W_tool_wxyz=[0.0, 1.0, 0.0, 0.0],
)  # fmt: skip


@pytest.mark.parametrize("msg", [WAVE_CMD, WAVE_REPLY, TDPA_CMD, TDPA_REPLY], ids=lambda m: m.TAG)
def test_scheme_messages_round_trip(msg: Message) -> None:
    data = encode(msg)
    assert len(data) < 400
    back = decode(data)
    assert type(back) is type(msg) and back == msg
    assert msg != dataclasses.replace(msg, seq=msg.seq + 1)  # equality can fail


@pytest.mark.parametrize(
    ("msg", "field", "value", "reason"),
    [
        (WAVE_CMD, 7, [0.0, float("nan"), 0.0], "u_wave: not finite"),
        (WAVE_CMD, 7, [0.0, 0.0, 1e6], "u_wave: magnitude"),
        (WAVE_CMD, 8, [0.0, 0.0], "u_integral: expected list of 3"),
        (WAVE_CMD, 4, [1.0, 1.0, 0.0, 0.0], "quat_W_tool_wxyz: norm"),
        (WAVE_REPLY, 3, [0.0, "x", 0.0], "v_wave: expected numbers"),
        (WAVE_REPLY, 4, [0.0, 0.0, float("inf")], "v_integral: not finite"),
        (WAVE_REPLY, 6, None, "quat_W_tool_wxyz"),
        (TDPA_CMD, 7, [0.0, -1e-3, 0.0], "energy_in_J: negative"),
        (TDPA_CMD, 7, [0.0, 0.0, 1e12], "energy_in_J: magnitude"),
        (TDPA_CMD, 3, [20.0, 0.0, 0.0], "p_W_tip_m: magnitude"),
        (TDPA_REPLY, 3, [0.0, 0.0, float("nan")], "f_measured_N: not finite"),
        (TDPA_REPLY, 4, [-1.0, 0.0, 0.0], "energy_in_J: negative"),
        (TDPA_REPLY, 5, None, "p_W_tip_m"),
        (TDPA_REPLY, 1, -3, "tick: out of range"),
    ],
)
def test_scheme_messages_bad_fields(msg: Message, field: int, value: Any, reason: str) -> None:
    raw = _raw(msg)
    raw[2][field] = value
    with pytest.raises(MessageError, match=f"{msg.TAG}.{reason}"):
        decode(_pack(raw))


def test_scheme_messages_need_every_field_and_the_schema() -> None:
    for msg in (WAVE_CMD, WAVE_REPLY, TDPA_CMD, TDPA_REPLY):
        raw = _raw(msg)
        with pytest.raises(MessageError, match="fields"):
            decode(_pack([raw[0], SCHEMA_VERSION, raw[2][:-1]]))
        with pytest.raises(MessageError, match="schema"):
            decode(_pack([raw[0], 4, raw[2]]))  # the layout before these types existed


# values that sit on, inside and outside the bounds the decoders check (ints for floats,
# bools for ints, the selected models' physical ranges, a non-unit quaternion's parts)
_EDGES: list[Any] = [
    *(0, 1, 2, -1, 3, True, False, 2**53, -(2**53), 2**53 - 1),
    *(0.0, -0.0, 1.0, -1.0, 0.5, 0.49, 2.5, 3.0, 3.01, -20.0, -20.5, 30.0, 30.5),
    *(1.01, 1.02, 0.7, 0.9995, 10.0, 10.5, -10.5, 1e3, 1.5e3, -1.5e3, 1e4, -2e4, 1e5, 2e5),
    *(1e7, -1.5e7, 1e9, -2e9, 2e11, float("nan"), float("inf"), -float("inf")),
    *(None, "x", b"x", [], [1.0, 2.0, 3.0], [1.0, 2.0, 3.0, 4.0], [True, False, True]),
]
_FAST = {
    PoseCommand: (messages_mod._dec_pose, messages_mod._dec_pose_checked),
    EnvironmentEstimate: (messages_mod._dec_estimate, messages_mod._dec_estimate_checked),
}
_PER_TICK = [m for m in SAMPLES if type(m) in _FAST] + [
    _pose(
        f_operator_N=[1.0, 2.0, 3.0],
        tau_operator_Nm=[0.0, 0.0, 0.1],
        ve_contact=[True, True, True],
        f_rendered_N=[0.0, 0.0, 8.5],
    ),
    _est(  # every optional field, every axis in confirmed contact, the models 2 1 2
        model=[2, 1, 2],
        contact=[True, True, True],
        confirmed=[True, True, True],
        f_measured_N=[0.0, 0.0, 5.0],
        tau_measured_Nm=[0.0, 0.1, 0.0],
        p_W_tip_m=[0.4, -0.1, 0.3],
        quat_W_tool_wxyz=[0.0, 1.0, 0.0, 0.0],
    ),
]


def _same_decoding(msg: Message, fields: list[Any]) -> None:
    """The one-pass decoder and the checked one of ``msg``'s type raise the same error on
    ``fields`` or build equal messages: the same fields in the same order, arrays of the
    same dtype and shape, read-only."""
    fast, checked = _FAST[type(msg)]
    try:
        want = checked(copy.deepcopy(fields))
    except MessageError as err:
        with pytest.raises(MessageError) as got:
            fast(fields)
        assert str(got.value) == str(err)
        return
    out = fast(fields)
    assert type(out) is type(want) and out == want
    assert list(out.__dict__) == list(want.__dict__)
    for name, v in want.__dict__.items():
        w = out.__dict__[name]
        assert type(w) is type(v), name
        if isinstance(v, np.ndarray):
            assert (w.dtype, w.shape, w.flags.writeable) == (v.dtype, v.shape, False), name


@pytest.mark.parametrize("msg", _PER_TICK, ids=lambda m: type(m).__name__)
def test_fast_decoders_agree_on_every_single_substitution(msg: Message) -> None:
    """``_dec_pose`` / ``_dec_estimate`` (one pass, for the messages of every tick) accept
    exactly what the checked decoders accept, with the same message or the same error:
    every field, and every element of every list field, replaced by every edge value."""
    base = _raw(msg)[2]
    _same_decoding(msg, copy.deepcopy(base))
    for i, value in enumerate(base):
        for edge in _EDGES:
            fields = copy.deepcopy(base)
            fields[i] = copy.deepcopy(edge)
            _same_decoding(msg, fields)
        for j in range(len(value) if isinstance(value, list) else 0):
            for edge in _EDGES:
                fields = copy.deepcopy(base)
                fields[i][j] = copy.deepcopy(edge)
                _same_decoding(msg, fields)


@PROP
@given(st.sampled_from(_PER_TICK), st.data())
def test_fast_decoders_agree_with_the_checked_ones(msg: Message, data: st.DataObject) -> None:
    """As above, for up to four random substitutions at once."""
    fields = _raw(msg)[2]
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(fields) - 1))
        value = st.sampled_from(_EDGES) | _leaf
        if isinstance(fields[i], list) and fields[i] and data.draw(st.booleans()):
            fields[i][data.draw(st.integers(0, len(fields[i]) - 1))] = data.draw(value)
        else:
            fields[i] = data.draw(value | _structures)
    _same_decoding(msg, fields)
