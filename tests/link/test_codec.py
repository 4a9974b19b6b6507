import logging

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.errors import MessageError, TeletwinError
from teletwin.geometry import SE3, SO3
from teletwin.link.codec import Decoder, decode, encode
from teletwin.link.messages import CameraImage, Command, Event, RgbdFrame, SiteState

finite = st.floats(-1e6, 1e6, allow_nan=False)
times = st.floats(0.0, 1e6, allow_nan=False)
seqs = st.integers(0, 2**63 - 1)
scalars = st.one_of(st.booleans(), st.integers(-(2**62), 2**62), finite, st.text(max_size=8))
mappings = st.dictionaries(st.text(min_size=1, max_size=8), scalars, max_size=4)


@st.composite
def poses(draw):
    rpy = [draw(st.floats(-3.0, 3.0)) for _ in range(3)]
    xyz = [draw(finite) for _ in range(3)]
    return SE3.from_rotation_and_translation(SO3.from_rpy_radians(*rpy), xyz)


@st.composite
def site_states(draw):
    n = draw(st.integers(0, 7))
    vec = st.lists(finite, min_size=n, max_size=n)
    return SiteState(
        seq=draw(seqs),
        t_s=draw(times),
        q_rad=np.array(draw(vec)),
        qd_rad_per_s=np.array(draw(vec)),
        T_world_ee=draw(poses()),
        gripper_opening_m=draw(st.floats(0.0, 0.2)),
        finger_force_n=np.array(draw(st.lists(finite, min_size=2, max_size=2))),
        wrist_wrench_n_nm=np.array(draw(st.lists(finite, min_size=6, max_size=6))),
        task_state=draw(mappings),
        executed_command_seq=draw(st.none() | seqs),
        executed_command_t_s=draw(st.none() | times),
        holding=draw(st.booleans()),
    )


@st.composite
def commands(draw):
    t = draw(times)
    return Command(
        seq=draw(seqs),
        t_s=t,
        expires_s=t + draw(st.floats(0.0, 100.0)),
        T_world_ee_target=draw(poses()),
        gripper_target_m=draw(st.floats(0.0, 0.2)),
        gripper_force_n=draw(st.floats(0.0, 1e3)),
        mode=draw(st.sampled_from(["move", "hold"])),
        session_id=draw(seqs),
    )


@st.composite
def rgbd_frames(draw):
    h, w = draw(st.integers(1, 4)), draw(st.integers(1, 4))
    rng = np.random.default_rng(draw(st.integers(0, 1000)))
    if draw(st.booleans()):
        depth = rng.uniform(0.0, 5.0, (h, w)).astype(np.float32)
    else:
        depth = rng.integers(0, 65536, (h, w)).astype(np.uint16)
    return RgbdFrame(
        seq=draw(seqs),
        t_s=draw(times),
        sensor="kinect",
        rgb=rng.integers(0, 256, (h, w, 3)).astype(np.uint8),
        depth=depth,
        K=np.array([[525.0, 0.0, 2.0], [0.0, 525.0, 2.0], [0.0, 0.0, 1.0]]),
        T_world_sensor=draw(poses()),
    )


events = st.builds(Event, seq=seqs, t_s=times, name=st.text(min_size=1, max_size=12), data=mappings)
raw_images = st.builds(
    lambda seq, t, h, w: CameraImage.raw(seq, t, "left", np.full((h, w, 3), 7, np.uint8)),
    seqs,
    times,
    st.integers(1, 5),
    st.integers(1, 5),
)
messages = st.one_of(site_states(), commands(), rgbd_frames(), events, raw_images)


def assert_same(a, b):
    assert type(a) is type(b)
    for name, va in vars(a).items():
        vb = getattr(b, name)
        if isinstance(a, RgbdFrame) and name == "depth" and va.dtype == np.float32:
            # 0.1 mm steps on the wire (all depths here are below 6.5535 m).
            assert vb.dtype == va.dtype
            assert_within_half_a_step(vb, va, steps_per_m=10_000)
        elif isinstance(va, SE3):
            # Decoding re-normalises the quaternion: equal to rounding, not bit for bit.
            np.testing.assert_allclose(vb.wxyz_xyz, va.wxyz_xyz, rtol=0, atol=1e-12)
        elif isinstance(va, np.ndarray):
            assert vb.dtype == va.dtype
            np.testing.assert_array_equal(vb, va)
        else:
            assert vb == va, name


def assert_within_half_a_step(got, sent, *, steps_per_m):
    """|got − sent| ≤ half a step, plus float32's own rounding of the two values (2 ulp);
    a valid depth under half a step becomes one step (it stays valid): ≤ 1 step there."""
    step_m = 1.0 / steps_per_m
    tol = np.where((sent > 0) & (sent < step_m / 2), step_m, step_m / 2)
    tol = tol + 2 * np.spacing(np.maximum(np.abs(sent), np.abs(got)))
    assert np.all(np.abs(got.astype(np.float64) - sent) <= tol)
    np.testing.assert_array_equal(got == 0, sent == 0)


@settings(max_examples=150, deadline=None)
@given(messages)
def test_encode_decode_round_trip(msg):
    assert_same(decode(encode(msg)), msg)


def test_encoding_is_not_pickle():
    data = encode(Event(seq=0, t_s=0.0, name="x"))
    assert not data.startswith(b"\x80")  # pickle protocol 2+ opcode
    assert msgpack.unpackb(data)["kind"] == "event"


def wire(msg):
    return msgpack.unpackb(encode(msg), raw=False)


def repack(w):
    return msgpack.packb(w, use_bin_type=True)


CMD = Command(
    seq=5, t_s=1.0, expires_s=2.0, T_world_ee_target=SE3.identity(), gripper_target_m=0.02
)
FRAME = RgbdFrame(
    seq=1,
    t_s=0.0,
    sensor="kinect",
    rgb=np.zeros((2, 2, 3), np.uint8),
    depth=np.ones((2, 2), np.float32),
    K=np.array([[525.0, 0.0, 1.0], [0.0, 525.0, 1.0], [0.0, 0.0, 1.0]]),
    T_world_sensor=SE3.identity(),
)


@pytest.mark.parametrize(
    ("mutate", "reason", "field"),
    [
        (lambda w: w.update(kind="teleport"), "unknown_kind", "kind"),
        (lambda w: w.update(version=FRAME.version + 1), "bad_version", "version"),
        (lambda w: w.pop("t_s"), "missing_field", "t_s"),
        (lambda w: w.update(colour="red"), "unknown_field", "colour"),
        (lambda w: w.update(t_s=float("nan")), "bad_field", "t_s"),
        (lambda w: w.update(t_s="soon"), "bad_field", "t_s"),
        (lambda w: w.update(T_world_sensor=[0, 0, 0, 0, 0, 0, 0]), "bad_field", "T_world_sensor"),
        (lambda w: w.update(T_world_sensor=[2, 0, 0, 0, 0, 0, 0]), "bad_field", "T_world_sensor"),
        (lambda w: w.update(T_world_sensor=[1, 0, 0]), "bad_field", "T_world_sensor"),
        (
            lambda w: w.update(T_world_sensor=[1, 0, 0, 0, True, 0, 0]),
            "bad_field",
            "T_world_sensor",
        ),
        (lambda w: w.update(sensor=""), "bad_field", "sensor"),
        (lambda w: w.update(seq=-3), "bad_field", "seq"),
    ],
)
def test_decode_names_what_is_wrong_in_a_map(mutate, reason, field):
    # States and commands have their fixed layout: tests/link/test_fixed_wire.py.
    w = wire(FRAME)
    mutate(w)
    with pytest.raises(MessageError) as info:
        decode(repack(w))
    assert info.value.reason == reason
    if field is not None:
        assert info.value.field == field


@pytest.mark.parametrize(
    "depth",
    [
        ["<f8", [2, 2], b"\x00" * 32],  # float64 depth is not a valid depth dtype
        ["<f4", [2, 2], b"\x00" * 15],  # too few bytes for the shape
        ["O", [2, 2], b"\x00" * 16],  # object arrays never cross the link
        [">f4", [2, 2], b"\x00" * 16],  # big-endian is not whitelisted
        ["<f4", [2, 2, 1, 1], b"\x00" * 16],  # too many axes
        ["<f4", [2, -2], b"\x00" * 16],
        ["<f4", [2, 2], np.full(4, np.nan, np.float32).tobytes()],  # NaN depth
        ["<f4", [2, 2]],
    ],
)
def test_decode_rejects_malformed_arrays(depth):
    w = wire(FRAME)
    w["depth"] = depth
    with pytest.raises(MessageError) as info:
        decode(repack(w))
    assert info.value.field == "depth"


def test_decoded_arrays_are_read_only():
    frame = decode(encode(FRAME))
    assert isinstance(frame, RgbdFrame)
    with pytest.raises(ValueError):
        frame.depth[0, 0] = 2.0
    with pytest.raises(ValueError):
        frame.rgb[0, 0, 0] = 2


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"", "not_msgpack"),
        (b"\xc1", "not_msgpack"),  # 0xc1 is never used in msgpack
        (repack([1, 2, 3]), "not_a_map"),
        (repack({1: 2}), "not_msgpack"),  # strict_map_key: only str or bytes keys parse
        ("a string", "not_bytes"),
    ],
)
def test_decode_rejects_garbage(data, reason):
    with pytest.raises(MessageError) as info:
        decode(data)
    assert info.value.reason == reason


def test_decode_rejects_oversized_input_before_parsing():
    with pytest.raises(MessageError) as info:
        decode(encode(FRAME), max_bytes=10)
    assert info.value.reason == "too_large"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64), st.integers(0, 200), st.integers(0, 255))
def test_corrupted_bytes_only_ever_raise_message_error(prefix, position, byte):
    data = bytearray(encode(CMD))
    data[position % len(data)] = byte
    for candidate in (bytes(data), prefix, prefix + bytes(data)):
        try:
            msg = decode(candidate)
        except MessageError:
            continue
        assert isinstance(msg, Command)  # a flip that lands in a value may still be valid


def test_decoder_counts_and_logs_drops(caplog):
    decoder = Decoder(name="site")
    good = encode(CMD)
    with caplog.at_level(logging.WARNING, logger="teletwin.link"):
        results = [decoder(b"\xc1") for _ in range(12)] + [decoder(good)]
    assert results[:12] == [None] * 12
    assert isinstance(results[12], Command)
    assert decoder.accepted == 1
    assert decoder.dropped == {"not_msgpack": 12}
    assert decoder.dropped_total == 12
    # Logged on the 1st and 10th drop only, so a flood of garbage cannot flood the log.
    assert len([r for r in caplog.records if "not_msgpack" in r.getMessage()]) == 2


# --------------------------------------------------------------- hostile input (issue 10)
@pytest.mark.parametrize(
    "shape",
    [
        [2**32, 2**32],  # 2**64 elements: numpy's int64 product wraps to 0, and 0 bytes "fit"
        [2**32, 2**32, 0],
        [0, 2**62, 4],
        [2**31, 2**31, 4],
        [0, 2**63, 2**63],
        [2**63],
        [2**64 - 1],
    ],
)
def test_array_shapes_that_overflow_int64_are_bad_fields(shape):
    w = wire(FRAME)
    w["depth"] = ["png", shape, "<f4", 10_000, wire(FRAME)["depth"][4]]
    with pytest.raises(MessageError) as info:
        decode(repack(w))
    assert (info.value.reason, info.value.field) == ("bad_field", "depth")
    decoder = Decoder()
    assert decoder(repack(w)) is None
    assert decoder.dropped == {"bad_field": 1}


def test_an_unforeseen_failure_in_a_field_check_is_a_message_error(monkeypatch):
    import teletwin.link.codec as codec

    def broken(wxyz_xyz):
        raise ZeroDivisionError("a bug in a field check")

    data = encode(FRAME)
    monkeypatch.setattr(codec, "SE3", broken)  # the check of the frame's pose
    with pytest.raises(MessageError, match="ZeroDivisionError") as info:
        decode(data)
    assert info.value.reason == "malformed"
    decoder = Decoder()
    assert decoder(data) is None
    assert decoder.dropped == {"malformed": 1}


ALL_KINDS = [
    CMD,
    FRAME,
    SiteState(
        seq=1,
        t_s=0.5,
        q_rad=np.zeros(4),
        qd_rad_per_s=np.zeros(4),
        T_world_ee=SE3.identity(),
        gripper_opening_m=0.04,
        finger_force_n=np.zeros(2),
        wrist_wrench_n_nm=np.zeros(6),
        task_state={"fan.on": True, "lever.angle_rad": 0.2},
        executed_command_seq=0,
        executed_command_t_s=0.4,
    ),
    CameraImage.raw(2, 0.1, "left", np.zeros((2, 3, 3), np.uint8)),
    CameraImage(3, 0.1, "left", "png", data=b"\x89PNG\r\n\x1a\n" + bytes(8)),
    Event(seq=4, t_s=0.2, name="request.image", data={"camera": "left"}),
]
ENCODED = [encode(m) for m in ALL_KINDS]

wire_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=6)
    | st.binary(max_size=12),
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=4), inner, max_size=4)
    ),
    max_leaves=12,
)
hostile_arrays = st.tuples(
    st.sampled_from(["<f8", "<f4", "|u1", "<u2", ">f8", "O", "<i8"]),
    st.lists(st.integers(0, 2**64 - 1) | st.sampled_from([0, 1, 2, 3, 2**31, 2**32]), max_size=4),
    st.binary(max_size=64),
).map(list)


def only_project_errors(data):
    """decode raises nothing but TeletwinError, a Decoder nothing at all; no NaN/inf out."""
    decoder = Decoder()
    out = decoder(data)
    try:
        msg = decode(data)
    except TeletwinError:
        assert out is None and decoder.dropped_total == 1
        return
    assert type(out) is type(msg)
    for name, v in vars(msg).items():
        if isinstance(v, SE3):
            v = v.wxyz_xyz
        if isinstance(v, float):
            assert np.isfinite(v), name
        if isinstance(v, np.ndarray) and v.dtype.kind == "f":
            assert np.all(np.isfinite(v)), name


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(ENCODED), st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255),
       st.sampled_from(["flip", "insert", "delete"])), min_size=1, max_size=4))  # fmt: skip
def test_mutated_bytes_of_every_kind_only_raise_project_errors(data, edits):
    b = bytearray(data)
    for pos, byte, op in edits:
        i = pos % (len(b) + 1)
        if op == "insert":
            b[i:i] = bytes([byte])
        elif b and op == "delete":
            del b[i % len(b)]
        elif b:
            b[i % len(b)] = byte
    only_project_errors(bytes(b))


@settings(max_examples=200, deadline=None)
@given(wire_values)
def test_random_msgpack_structures_only_raise_project_errors(value):
    only_project_errors(msgpack.packb(value, use_bin_type=True))


MAP_KINDS = [m for m in ALL_KINDS if not isinstance(m, Command | SiteState)]
"""(States and commands have a fixed layout: tests/link/test_fixed_wire.py holds their
decoder to their constructors' verdicts, field by field.)"""


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(MAP_KINDS), st.data())
def test_a_wrong_value_in_any_field_only_raises_project_errors(msg, data):
    w = wire(msg)
    for name in data.draw(st.lists(st.sampled_from(sorted(w)), min_size=1, max_size=3)):
        w[name] = data.draw(wire_values | hostile_arrays, label=name)
    only_project_errors(repack(w))


# --------------------------------------------------------------- compressed RGB-D (issue 11)
def kinect_frame(*, rgb_encoding="png", seed=0):
    """640×480: a table plane tilted away from the sensor, 0.6–3.2 m, Kinect v1 noise and
    disparity quantisation (0 outside 0.5–4 m), flat-shaded colour."""
    from teletwin.camera import add_kinect_noise

    rng = np.random.default_rng(seed)
    v = np.arange(480, dtype=np.float64)[:, None]
    true_m = np.broadcast_to(0.6 + 2.6 * (1.0 - v / 479.0) ** 2, (480, 640))
    depth = add_kinect_noise(true_m, rng).astype(np.float32)
    depth[200:260, 300:380] = 0.0  # a drop-out
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[..., 0] = (40 + 150 * v / 479.0).astype(np.uint8)
    rgb[..., 1] = 90
    rgb[300:380, 200:260] = (200, 30, 30)
    return RgbdFrame(
        seq=1,
        t_s=0.0,
        sensor="rgbd",
        rgb=rgb,
        depth=depth,
        K=np.array([[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]]),
        T_world_sensor=SE3.identity(),
        rgb_encoding=rgb_encoding,
    )


def test_a_kinect_frame_crosses_in_under_40_percent_of_its_raw_size_losslessly():
    frame = kinect_frame()
    raw_bytes = frame.rgb.nbytes + frame.depth.nbytes  # 921,600 + 1,228,800
    data = encode(frame)
    assert len(data) <= 0.40 * raw_bytes
    back = decode(data)
    assert isinstance(back, RgbdFrame) and back.version == 2
    np.testing.assert_array_equal(back.rgb, frame.rgb)  # PNG: bit-exact colour
    assert_within_half_a_step(back.depth, frame.depth, steps_per_m=10_000)
    assert int(np.count_nonzero(frame.depth == 0)) >= 60 * 80  # the drop-out stayed invalid
    assert back.depth_m().dtype == np.float32


def test_jpeg_colour_is_an_option_smaller_and_close():
    rng = np.random.default_rng(3)
    base = kinect_frame()
    noisy_rgb = np.clip(base.rgb + rng.normal(0, 3, base.rgb.shape), 0, 255).astype(np.uint8)
    png = RgbdFrame(**{**vars(base), "rgb": noisy_rgb})
    jpeg = RgbdFrame(**{**vars(base), "rgb": noisy_rgb, "rgb_encoding": "jpeg"})
    back = decode(encode(jpeg))
    assert isinstance(back, RgbdFrame) and back.rgb_encoding == "jpeg"
    assert len(encode(jpeg)) < len(encode(png))
    # Quality 90 on σ = 3 noise: the mean error stays within the noise itself.
    assert float(np.mean(np.abs(back.rgb.astype(int) - noisy_rgb))) < 3.0
    assert_within_half_a_step(back.depth, base.depth, steps_per_m=10_000)  # depth still exact


def test_millimetre_depth_crosses_bit_exact_and_far_depth_in_millimetre_steps():
    mm = np.array([[0, 1, 999], [4000, 65534, 65535]], np.uint16)
    frame = RgbdFrame(**{**vars(FRAME), "rgb": np.zeros((2, 3, 3), np.uint8), "depth": mm})
    back = decode(encode(frame))
    assert back.depth.dtype == np.uint16
    np.testing.assert_array_equal(back.depth, mm)
    far = np.array([[0.0, 7.25031, 65.535]], np.float32)  # beyond 6.5535 m: 1 mm steps
    frame = RgbdFrame(**{**vars(FRAME), "rgb": np.zeros((1, 3, 3), np.uint8), "depth": far})
    assert wire(frame)["depth"][3] == 1_000
    assert_within_half_a_step(decode(encode(frame)).depth, far, steps_per_m=1_000)


def bomb_png(height, width):
    """A real 16-bit grey PNG of height × width zeros: a few kB that decode to 2·h·w bytes."""
    import cv2

    ok, buf = cv2.imencode(".png", np.zeros((height, width), np.uint16))
    assert ok
    return buf.tobytes()


def test_a_png_bomb_is_refused_from_its_declared_size_without_being_decoded(monkeypatch):
    import teletwin.link.compression as compression

    bomb = bomb_png(4000, 4000)  # 32 MB decoded, ~35 kB on the wire
    assert len(bomb) < 100_000
    imdecode = compression.cv2.imdecode

    def imdecode_all_but_the_bomb(buf, flags):
        assert buf.tobytes() != bomb, "the bomb must be refused before it is decoded"
        return imdecode(buf, flags)

    monkeypatch.setattr(compression.cv2, "imdecode", imdecode_all_but_the_bomb)
    # Declared as what it is: more than max_bytes once decoded.
    w = wire(FRAME)
    w["rgb"] = ["png", [4000, 4000, 3], wire(FRAME)["rgb"][2]]
    w["depth"] = ["png", [4000, 4000], "<f4", 10_000, bomb]
    with pytest.raises(MessageError, match="declares 4000×4000 pixels") as info:
        decode(repack(w), max_bytes=16 * 1024 * 1024)
    assert (info.value.reason, info.value.field) == ("bad_field", "rgb")
    # Declared small, but the file's own header says 4000×4000.
    w = wire(FRAME)
    w["depth"][4] = bomb
    with pytest.raises(MessageError, match="file declares png 4000×4000") as info:
        decode(repack(w))
    assert (info.value.reason, info.value.field) == ("bad_field", "depth")
    decoder = Decoder()
    assert decoder(repack(w)) is None
    assert decoder.dropped == {"bad_field": 1}


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda w: w["rgb"].__setitem__(0, "webp"), "rgb"),
        (lambda w: w["rgb"].__setitem__(0, "jpeg"), "rgb"),  # PNG bytes called JPEG
        (lambda w: w["rgb"].__setitem__(2, w["rgb"][2][:40]), "rgb"),  # cut inside the data
        (lambda w: w["rgb"].__setitem__(2, b"GIF89a" + bytes(40)), "rgb"),
        (lambda w: w["rgb"].__setitem__(1, [2, 2, 4]), "rgb"),
        (lambda w: w["rgb"].__setitem__(2, w["depth"][4]), "rgb"),  # a grey 16-bit PNG
        (lambda w: w["depth"].__setitem__(4, w["rgb"][2]), "depth"),  # an 8-bit colour PNG
        (lambda w: w["depth"].__setitem__(3, 7), "depth"),  # not a depth unit
        (lambda w: w["depth"].__setitem__(3, 10_000.0), "depth"),
        (lambda w: w["depth"].__setitem__(2, "<u2"), "depth"),  # millimetres need 1000/m
        (lambda w: w["depth"].__setitem__(2, "<f8"), "depth"),
        (lambda w: w["depth"].__setitem__(1, [2, 3]), "depth"),  # not the rgb's size
        (lambda w: w["depth"].__setitem__(0, "zstd"), "depth"),
        (lambda w: w["depth"].pop(), "depth"),
        (lambda w: w.update(rgb_encoding="png"), "rgb_encoding"),  # travels inside rgb
    ],
)
def test_malformed_compressed_images_are_bad_fields_named(mutate, field):
    w = wire(FRAME)
    mutate(w)
    with pytest.raises(MessageError) as info:
        decode(repack(w))
    assert info.value.field == field
    assert Decoder()(repack(w)) is None
