"""The fixed layout of states and commands, checked against the layout written down in
``teletwin.link.fixed_wire`` (the bytes here are packed from it, not by the module) and
against the messages' own constructors: the decoder must accept exactly what they accept."""

import math
import struct
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from teletwin.errors import GeometryError, MessageError, TeletwinError
from teletwin.geometry import SE3, SO3
from teletwin.link.codec import Decoder, decode, encode
from teletwin.link.messages import Command, SiteState

NAN, INF = math.nan, math.inf
POSE = SE3.from_rotation_and_translation(SO3.from_rpy_radians(0.1, -0.2, 0.3), [0.4, 0.0, 0.2])
UNIT = tuple(POSE.wxyz_xyz.tolist())


# --------------------------------------------------------------- the documented layout
def packb(value: Any) -> bytes:
    out = msgpack.packb(value)
    assert isinstance(out, bytes)
    return out


def pack_command(**fields: Any) -> bytes:
    f: dict[str, Any] = {
        "tag": 0x43,
        "version": 2,
        "mode": 0,
        "seq": 5,
        "session_id": 7,
        "t_s": 1.0,
        "expires_s": 2.0,
        "pose": UNIT,
        "gripper_target_m": 0.02,
        "gripper_force_n": 10.0,
    } | fields
    return struct.pack(
        "<BBBQQ11d",
        f["tag"],
        f["version"],
        f["mode"],
        f["seq"],
        f["session_id"],
        f["t_s"],
        f["expires_s"],
        *f["pose"],
        f["gripper_target_m"],
        f["gripper_force_n"],
    )


def pack_state(**fields: Any) -> bytes:
    f: dict[str, Any] = {
        "version": 1,
        "flags": 0b111,
        "seq": 3,
        "exec_seq": 2,
        "t_s": 1.25,
        "exec_t_s": 1.0,
        "pose": UNIT,
        "opening_m": 0.05,
        "force_n": (1.0, 2.0),
        "wrench": (0.0, 0.1, 0.2, 0.3, 0.4, 0.5),
        "q": (0.1, 0.2, 0.3, 0.4),
        "qd": (0.0, -0.1, 0.0, 0.1),
        "task": {"lever.angle_rad": 0.3, "fan.on": True},
    } | fields
    task = f["task"] if isinstance(f["task"], bytes) else packb(f["task"])
    n = f.get("n", len(f["q"]))
    head = struct.pack(
        "<BBBBIQQ", 0x53, f["version"], f["flags"], n, f.get("task_len", len(task)), f["seq"],
        f["exec_seq"],
    )  # fmt: skip
    floats = (f["t_s"], f["exec_t_s"], *f["pose"], f["opening_m"], *f["force_n"], *f["wrench"])
    body = struct.pack(f"<{len(floats) + len(f['q']) + len(f['qd'])}d", *floats, *f["q"], *f["qd"])
    return head + body + task


STATE = SiteState(
    seq=3,
    t_s=1.25,
    q_rad=np.array([0.1, 0.2, 0.3, 0.4]),
    qd_rad_per_s=np.array([0.0, -0.1, 0.0, 0.1]),
    T_world_ee=POSE,
    gripper_opening_m=0.05,
    finger_force_n=np.array([1.0, 2.0]),
    wrist_wrench_n_nm=np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5]),
    task_state={"lever.angle_rad": 0.3, "fan.on": True},
    executed_command_seq=2,
    executed_command_t_s=1.0,
    holding=True,
)
CMD = Command(
    seq=5,
    t_s=1.0,
    expires_s=2.0,
    T_world_ee_target=POSE,
    gripper_target_m=0.02,
    gripper_force_n=10.0,
    session_id=7,
)


def test_encode_writes_the_documented_layout():
    assert encode(CMD) == pack_command()
    assert len(encode(CMD)) == 107
    assert encode(STATE) == pack_state()
    task = packb(dict(STATE.task_state))
    assert len(encode(STATE)) == 168 + 16 * 4 + len(task)
    held = SiteState(**{**vars(STATE), "holding": False, "executed_command_seq": None})
    assert encode(held) == pack_state(flags=0b100, exec_seq=0)
    hold = Command(**{**vars(CMD), "mode": "hold"})
    assert encode(hold) == pack_command(mode=1)


def test_decode_reads_the_documented_layout_into_frozen_messages():
    state = decode(pack_state())
    assert isinstance(state, SiteState)
    for name, value in vars(STATE).items():
        got = getattr(state, name)
        if isinstance(value, SE3):
            np.testing.assert_allclose(got.wxyz_xyz, value.wxyz_xyz, rtol=0, atol=1e-15)
        elif isinstance(value, np.ndarray):
            assert got.dtype == np.float64 and got.shape == value.shape
            np.testing.assert_array_equal(got, value)
        else:
            assert got == value, name
    for arr in (state.q_rad, state.qd_rad_per_s, state.finger_force_n, state.wrist_wrench_n_nm):
        with pytest.raises(ValueError):
            arr[0] = 1.0
        with pytest.raises(ValueError):
            arr.flags.writeable = True
    with pytest.raises(TypeError):
        state.task_state["fan.on"] = False  # type: ignore[index]
    absent = decode(pack_state(flags=0, exec_seq=0, exec_t_s=0.0))
    assert isinstance(absent, SiteState)
    assert (absent.executed_command_seq, absent.executed_command_t_s, absent.holding) == (
        None,
        None,
        False,
    )
    assert decode(pack_command(mode=1)).mode == "hold"  # type: ignore[union-attr]


def test_a_decoded_pose_is_an_se3_like_any_other_and_unit_to_rounding():
    off_by_1e7 = (1.0 + 1e-7, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3)  # within 1e-6: normalised
    for data, name in (
        (pack_command(), "T_world_ee_target"),
        (pack_state(), "T_world_ee"),
        (pack_command(pose=off_by_1e7), "T_world_ee_target"),
        (pack_state(pose=off_by_1e7), "T_world_ee"),
    ):
        pose = getattr(decode(data), name)
        assert type(pose) is SE3 and vars(pose).keys() == vars(POSE).keys()
        assert pose.wxyz_xyz.dtype == np.float64 and pose.wxyz_xyz.shape == (7,)
        assert not pose.wxyz_xyz.flags.writeable
        assert abs(float(np.linalg.norm(pose.wxyz_xyz[:4])) - 1.0) < 1e-15
        built = SE3(np.array(struct.unpack_from("<7d", data, 35 if data[0] == 0x43 else 40)))
        np.testing.assert_allclose(pose.wxyz_xyz, built.wxyz_xyz, rtol=0, atol=1e-15)
        np.testing.assert_allclose((pose @ POSE).wxyz_xyz, (built @ POSE).wxyz_xyz, atol=1e-15)


def test_a_state_decoded_from_a_bytearray_does_not_follow_later_writes():
    buf = bytearray(pack_state())
    state = decode(buf)  # type: ignore[arg-type]  # bytes-like is accepted
    buf[24 + 8 * 18 : 24 + 8 * 19] = struct.pack("<d", 99.0)  # q_rad[0] in the buffer
    assert state.q_rad[0] == 0.1  # type: ignore[union-attr]


# --------------------------------------------------------------- named malformations
@pytest.mark.parametrize(
    ("data", "reason", "field"),
    [
        (pack_command(version=1), "bad_version", "version"),
        (pack_command(version=3), "bad_version", "version"),
        (b"C", "bad_version", "version"),
        (pack_command()[:-1], "bad_size", None),  # truncated
        (pack_command() + b"\x00", "bad_size", None),  # oversize
        (pack_command(expires_s=NAN), "bad_field", "expires_s"),
        (pack_command(t_s=INF, expires_s=INF), "bad_field", "t_s"),
        (pack_command(expires_s=0.5), "bad_field", "expires_s"),  # before t_s
        (pack_command(pose=(0.0,) * 7), "bad_field", "T_world_ee_target"),
        (pack_command(pose=(2.0, 0, 0, 0, 0, 0, 0)), "bad_field", "T_world_ee_target"),
        (pack_command(pose=(1.0, 0, 0, 0, NAN, 0, 0)), "bad_field", "T_world_ee_target"),
        (pack_command(mode=2), "bad_field", "mode"),
        (pack_command(seq=2**63), "bad_field", "seq"),
        (pack_command(session_id=2**64 - 1), "bad_field", "session_id"),
        (pack_command(gripper_target_m=-0.001), "bad_field", "gripper_target_m"),
        (pack_command(gripper_force_n=-INF), "bad_field", "gripper_force_n"),
        (pack_state(version=2), "bad_version", "version"),
        (pack_state()[:-1], "bad_size", None),
        (pack_state() + b"\x80", "bad_size", None),
        (pack_state()[:100], "bad_size", None),
        (pack_state(n=5), "bad_size", None),  # declares a joint the bytes do not hold
        (pack_state(n=255), "bad_size", None),
        (pack_state(task_len=2**32 - 1), "bad_size", None),
        (pack_state(flags=0b1000), "bad_field", "flags"),
        (pack_state(flags=0b101, exec_seq=9), "bad_field", "executed_command_seq"),
        (pack_state(flags=0b011, exec_t_s=0.5), "bad_field", "executed_command_t_s"),
        (pack_state(flags=0b011, exec_t_s=NAN), "bad_field", "executed_command_t_s"),
        (pack_state(seq=2**63), "bad_field", "seq"),
        (pack_state(exec_seq=2**64 - 1), "bad_field", "executed_command_seq"),
        (pack_state(t_s=-INF), "bad_field", "t_s"),
        (pack_state(q=(0.0, NAN, 0.0, 0.0)), "bad_field", "q_rad"),
        (pack_state(qd=(0.0, 0.0, 0.0, INF)), "bad_field", "qd_rad_per_s"),
        (pack_state(force_n=(NAN, 0.0)), "bad_field", "finger_force_n"),
        (pack_state(wrench=(0.0,) * 5 + (INF,)), "bad_field", "wrist_wrench_n_nm"),
        (pack_state(opening_m=-1e-9), "bad_field", "gripper_opening_m"),
        (pack_state(pose=(1.0, 1.0, 0, 0, 0, 0, 0)), "bad_field", "T_world_ee"),
        (pack_state(task=[1, 2]), "bad_field", "task_state"),
        (pack_state(task={"x": NAN}), "bad_field", "task_state"),
        (pack_state(task={"x": [1]}), "bad_field", "task_state"),
        (pack_state(task={"x": None}), "bad_field", "task_state"),
        (pack_state(task={"": 1}), "bad_field", "task_state"),
        (pack_state(task={b"x": 1}), "bad_field", "task_state"),
        (pack_state(task=b"\xc1"), "bad_field", "task_state"),  # not msgpack
        (pack_state(task=b"\x80\x80"), "bad_field", "task_state"),  # a map, then more
        (pack_state(task=b"\x81\xa1x\xa2\xff\xfe"), "bad_field", "task_state"),  # not UTF-8
        (pack_state(task=b""), "bad_field", "task_state"),
    ],
)
def test_a_malformed_state_or_command_is_refused_with_its_field_named(data, reason, field):
    with pytest.raises(MessageError) as info:
        decode(data)
    assert (info.value.reason, info.value.field) == (reason, field)
    decoder = Decoder()
    assert decoder(data) is None
    assert decoder.dropped == {reason: 1}


def test_every_truncation_of_a_state_or_command_is_a_counted_drop():
    for good in (
        pack_state(),
        pack_command(),
        encode(SiteState(**{**vars(STATE), "task_state": {}})),
    ):
        decoder = Decoder()
        for end in range(len(good)):
            assert decoder(good[:end]) is None
        # b"" is not msgpack; every other prefix is a state or command of the wrong length.
        assert decoder.dropped_total == len(good)
        assert decoder.dropped.get("bad_size", 0) >= len(good) - 3


@pytest.mark.parametrize("kind", ["command", "site_state"])
def test_a_map_of_a_fixed_layout_kind_is_an_unsupported_version(kind):
    wire = {"kind": kind, "version": 2, "seq": 1, "t_s": 0.0}
    with pytest.raises(MessageError, match="fixed layout") as info:
        decode(packb(wire))
    assert (info.value.reason, info.value.field) == ("bad_version", "version")


def test_a_state_with_more_joints_than_the_layout_carries_is_refused_at_encode():
    big = SiteState(**{**vars(STATE), "q_rad": np.zeros(256), "qd_rad_per_s": np.zeros(256)})
    with pytest.raises(MessageError, match="at most 255") as info:
        encode(big)
    assert info.value.field == "q_rad"
    ok = SiteState(**{**vars(STATE), "q_rad": np.zeros(255), "qd_rad_per_s": np.ones(255)})
    np.testing.assert_array_equal(decode(encode(ok)).qd_rad_per_s, np.ones(255))  # type: ignore[union-attr]


def test_an_unforeseen_failure_in_a_fixed_layout_check_is_a_message_error(monkeypatch):
    import teletwin.link.fixed_wire as fixed_wire

    def broken(*args):
        raise ZeroDivisionError("a bug in the decoder")

    monkeypatch.setattr(fixed_wire, "_pose", broken)
    for data in (pack_command(), pack_state()):
        with pytest.raises(MessageError, match="ZeroDivisionError") as info:
            decode(data)
        assert info.value.reason == "malformed"


# --------------------------------------------------------------- same verdicts as the constructors
def verdict(build):
    """None if ``build()`` gives a message, else the field its MessageError names."""
    try:
        build()
    except MessageError as exc:
        return exc.field
    return None


def pose_of(wxyz_xyz, name):
    """The pose as the decoder must see it: SE3's own checks, and a norm within 1e-6 of 1."""
    try:
        pose = SE3(np.array(wxyz_xyz, dtype=np.float64))
    except GeometryError as exc:
        raise MessageError(str(exc), reason="bad_field", field=name) from exc
    w, x, y, z = wxyz_xyz[:4]
    if not abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) <= 1e-6:
        raise MessageError("norm", reason="bad_field", field=name)
    return pose


hostile_floats = st.one_of(
    st.floats(-1e3, 1e3),
    st.sampled_from([NAN, INF, -INF, 1e308, -1e308, -0.0, 0.0, 5e-324, -5e-324]),
)
hostile_ints = st.one_of(st.integers(0, 100), st.sampled_from([2**63 - 1, 2**63, 2**64 - 1]))
hostile_poses = st.one_of(
    st.just(UNIT),
    st.tuples(*[hostile_floats] * 7),
    st.tuples(
        st.sampled_from([1.0, 1.0 + 5e-7, 1.0 + 2e-6, 0.5, 0.0]),
        *[st.just(0.0)] * 3,
        *[hostile_floats] * 3,
    ),
    st.just((0.5, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0)),
)
scalars = st.one_of(
    st.booleans(), st.integers(-(2**63), 2**64 - 1), hostile_floats, st.text(max_size=4),
    st.none(), st.binary(max_size=3), st.lists(st.integers(), max_size=2),
)  # fmt: skip
hostile_tasks = st.dictionaries(st.text(max_size=5), scalars, max_size=3)
COMMAND_FIELDS = {
    "seq": hostile_ints,
    "session_id": hostile_ints,
    "t_s": hostile_floats,
    "expires_s": hostile_floats,
    "pose": hostile_poses,
    "gripper_target_m": hostile_floats,
    "gripper_force_n": hostile_floats,
    "mode": st.integers(0, 255),
}
STATE_FIELDS = {
    "seq": hostile_ints,
    "t_s": hostile_floats,
    "pose": hostile_poses,
    "opening_m": hostile_floats,
    "force_n": st.tuples(hostile_floats, hostile_floats),
    "wrench": st.tuples(*[hostile_floats] * 6),
    "q": st.lists(hostile_floats, min_size=4, max_size=4).map(tuple),
    "qd": st.lists(hostile_floats, min_size=4, max_size=4).map(tuple),
    "task": hostile_tasks,
    "exec_seq": hostile_ints,
    "exec_t_s": hostile_floats,
}


def command_by_constructor(f):
    return Command(
        seq=f["seq"],
        t_s=f["t_s"],
        expires_s=f["expires_s"],
        T_world_ee_target=pose_of(f["pose"], "T_world_ee_target"),
        gripper_target_m=f["gripper_target_m"],
        gripper_force_n=f["gripper_force_n"],
        mode={0: "move", 1: "hold"}.get(f["mode"], f"code {f['mode']}"),  # type: ignore[arg-type]
        session_id=f["session_id"],
    )


def state_by_constructor(f):
    return SiteState(
        seq=f["seq"],
        t_s=f["t_s"],
        q_rad=np.array(f["q"]),
        qd_rad_per_s=np.array(f["qd"]),
        T_world_ee=pose_of(f["pose"], "T_world_ee"),
        gripper_opening_m=f["opening_m"],
        finger_force_n=np.array(f["force_n"]),
        wrist_wrench_n_nm=np.array(f["wrench"]),
        task_state=f["task"],
        executed_command_seq=f["exec_seq"],
        executed_command_t_s=f["exec_t_s"],
        holding=True,
    )


BASE_COMMAND = {
    "seq": 5, "session_id": 7, "t_s": 1.0, "expires_s": 2.0, "pose": UNIT,
    "gripper_target_m": 0.02, "gripper_force_n": 10.0, "mode": 0,
}  # fmt: skip
BASE_STATE = {
    "seq": 3, "t_s": 1.25, "pose": UNIT, "opening_m": 0.05, "force_n": (1.0, 2.0),
    "wrench": (0.0,) * 6, "q": (0.1,) * 4, "qd": (0.0,) * 4, "task": {"a": 1},
    "exec_seq": 2, "exec_t_s": 1.0,
}  # fmt: skip


def same_verdict(data, build, *, one_field):
    expected = verdict(build)
    try:
        msg = decode(data)
    except MessageError as exc:
        event(f"refused: {exc.reason}")
        assert expected is not None, f"decode refused ({exc}) what the constructor accepts"
        assert exc.reason in ("bad_field", "bad_size")
        if one_field:  # the one hostile value: both must blame the same field
            assert exc.field == expected, (exc, expected)
        return
    event("accepted")
    assert expected is None, f"decode accepted what the constructor refuses ({expected})"
    built = build()
    for name, value in vars(built).items():
        got = getattr(msg, name)
        if isinstance(value, SE3):
            np.testing.assert_allclose(got.wxyz_xyz, value.wxyz_xyz, rtol=0, atol=1e-15)
        elif isinstance(value, np.ndarray):
            assert got.dtype == value.dtype and not got.flags.writeable
            np.testing.assert_array_equal(got, value)
        else:
            assert got == value and type(got) is type(value), name


@settings(max_examples=400, deadline=None)
@given(st.data())
def test_a_command_decodes_exactly_when_its_constructor_accepts_its_values(data):
    one = data.draw(st.booleans())
    if one:  # one hostile field, the others valid
        name = data.draw(st.sampled_from(sorted(COMMAND_FIELDS)))
        f = BASE_COMMAND | {name: data.draw(COMMAND_FIELDS[name], label=name)}
    else:
        f = {n: data.draw(s, label=n) for n, s in COMMAND_FIELDS.items()}
    same_verdict(
        pack_command(**f),
        lambda: command_by_constructor(f),
        one_field=one and not (f["t_s"] > f["expires_s"] or math.isnan(f["t_s"])),
    )


@settings(max_examples=400, deadline=None)
@given(st.data())
def test_a_state_decodes_exactly_when_its_constructor_accepts_its_values(data):
    one = data.draw(st.booleans())
    if one:
        name = data.draw(st.sampled_from(sorted(STATE_FIELDS)))
        f = BASE_STATE | {name: data.draw(STATE_FIELDS[name], label=name)}
    else:
        f = {n: data.draw(s, label=n) for n, s in STATE_FIELDS.items()}
    try:
        packed = pack_state(**f)
    except (TypeError, ValueError, OverflowError):  # msgpack cannot carry it at all
        return
    same_verdict(packed, lambda: state_by_constructor(f), one_field=one)


EDITS = st.tuples(
    st.integers(0, 10**6), st.integers(0, 255), st.sampled_from(["flip", "insert", "delete"])
)


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from([pack_state(), pack_command(), pack_state(q=(), qd=(), task={})]),
    st.lists(EDITS, min_size=1, max_size=4),
)
def test_mutated_fixed_layout_bytes_only_raise_project_errors(data, edits):
    b = bytearray(data)
    for pos, byte, op in edits:
        i = pos % (len(b) + 1)
        if op == "insert":
            b[i:i] = bytes([byte])
        elif b and op == "delete":
            del b[i % len(b)]
        elif b:
            b[i % len(b)] = byte
    decoder = Decoder()
    out = decoder(bytes(b))
    try:
        msg = decode(bytes(b))
    except TeletwinError:
        assert out is None and decoder.dropped_total == 1
        return
    assert type(out) is type(msg)
    for name, v in vars(msg).items():
        v = v.wxyz_xyz if isinstance(v, SE3) else v
        if isinstance(v, float | np.ndarray):
            assert np.all(np.isfinite(v)), name
