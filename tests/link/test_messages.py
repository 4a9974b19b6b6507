import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.errors import LinkError, MessageError
from teletwin.geometry import SE3, SO3
from teletwin.link.messages import CameraImage, Command, Event, RgbdFrame, SiteState

POSE = SE3.from_rotation_and_translation(SO3.from_rpy_radians(0.1, -0.2, 0.3), [0.4, 0.0, 0.2])


def site_state(**overrides):
    kwargs = dict(
        seq=3,
        t_s=1.25,
        q_rad=np.zeros(4),
        qd_rad_per_s=np.zeros(4),
        T_world_ee=POSE,
        gripper_opening_m=0.05,
        finger_force_n=np.array([1.0, 2.0]),
        wrist_wrench_n_nm=np.zeros(6),
    )
    kwargs.update(overrides)
    return SiteState(**kwargs)


def test_site_state_freezes_its_arrays():
    q = np.arange(4.0)
    msg = site_state(q_rad=q)
    q[0] = 99.0  # the caller's array is copied, so the message does not change
    assert msg.q_rad[0] == 0.0
    with pytest.raises(ValueError):
        msg.q_rad[0] = 1.0


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"seq": -1}, "seq"),
        ({"seq": True}, "seq"),
        ({"t_s": math.nan}, "t_s"),
        ({"qd_rad_per_s": np.zeros(3)}, "qd_rad_per_s"),
        ({"finger_force_n": np.array([1.0, math.inf])}, "finger_force_n"),
        ({"gripper_opening_m": -0.001}, "gripper_opening_m"),
        ({"T_world_ee": np.zeros(7)}, "T_world_ee"),
        ({"task_state": {"lever.angle_rad": math.nan}}, "task_state"),
        ({"task_state": {"x": [1, 2]}}, "task_state"),
        ({"holding": 1}, "holding"),
    ],
)
def test_site_state_rejects_bad_fields_by_name(overrides, field):
    with pytest.raises(MessageError, match=field) as info:
        site_state(**overrides)
    assert info.value.field == field
    assert info.value.reason == "bad_field"
    assert isinstance(info.value, LinkError)


def test_command_expiry_must_not_precede_issue_time():
    Command(seq=0, t_s=2.0, expires_s=2.0, T_world_ee_target=POSE, gripper_target_m=0.0)
    with pytest.raises(MessageError, match="expires_s"):
        Command(seq=0, t_s=2.0, expires_s=1.9, T_world_ee_target=POSE, gripper_target_m=0.0)
    with pytest.raises(MessageError, match="mode"):
        Command(
            seq=0,
            t_s=2.0,
            expires_s=3.0,
            T_world_ee_target=POSE,
            gripper_target_m=0.0,
            mode="run",  # type: ignore[arg-type]
        )


def test_camera_image_raw_and_png_give_the_same_pixels():
    rng = np.random.default_rng(0)
    pixels = rng.integers(0, 256, size=(12, 16, 3), dtype=np.uint8)
    raw = CameraImage.raw(0, 0.0, "left", pixels)
    png = CameraImage.compress(0, 0.0, "left", pixels, encoding="png")
    assert png.data.startswith(b"\x89PNG")
    # PNG is lossless, so decoding must give back exactly the RGB pixels (not BGR).
    np.testing.assert_array_equal(png.to_array(), pixels)
    np.testing.assert_array_equal(raw.to_array(), pixels)


def test_camera_image_rejects_wrong_payloads():
    with pytest.raises(MessageError, match="pixels"):
        CameraImage(0, 0.0, "left", "raw")
    with pytest.raises(MessageError, match="magic"):
        CameraImage(0, 0.0, "left", "jpeg", data=b"\x89PNG\r\n\x1a\nxxxx")
    with pytest.raises(MessageError, match="pixels"):
        CameraImage.raw(0, 0.0, "left", np.zeros((4, 4, 4), np.uint8))
    with pytest.raises(MessageError, match="dtype"):
        CameraImage.raw(0, 0.0, "left", np.zeros((4, 4, 3), np.float32))


def test_rgbd_depth_in_millimetres_reads_as_metres():
    frame = RgbdFrame(
        seq=0,
        t_s=0.0,
        sensor="kinect",
        rgb=np.zeros((2, 3, 3), np.uint8),
        depth=np.array([[0, 1000, 1500], [2, 3, 65535]], np.uint16),
        K=np.array([[525.0, 0, 1.5], [0, 525.0, 1.0], [0, 0, 1]]),
        T_world_sensor=POSE,
    )
    np.testing.assert_allclose(frame.depth_m()[0], [0.0, 1.0, 1.5], rtol=1e-7)
    assert frame.depth_m().dtype == np.float32


def test_rgbd_rejects_mismatched_depth_and_negative_depth():
    base = dict(
        seq=0,
        t_s=0.0,
        sensor="kinect",
        rgb=np.zeros((2, 3, 3), np.uint8),
        K=np.array([[525.0, 0, 1.5], [0, 525.0, 1.0], [0, 0, 1]]),
        T_world_sensor=POSE,
    )
    with pytest.raises(MessageError, match="depth"):
        RgbdFrame(depth=np.zeros((3, 2), np.float32), **base)
    with pytest.raises(MessageError, match="depth"):
        RgbdFrame(depth=-np.ones((2, 3), np.float32), **base)
    with pytest.raises(MessageError, match="depth"):
        RgbdFrame(depth=np.zeros((2, 3), np.float64), **base)


def test_rgbd_depth_and_colour_encoding_must_fit_the_wire():
    base = dict(
        seq=0,
        t_s=0.0,
        sensor="kinect",
        rgb=np.zeros((1, 2, 3), np.uint8),
        K=np.array([[525.0, 0, 1.5], [0, 525.0, 1.0], [0, 0, 1]]),
        T_world_sensor=POSE,
    )
    # 65,535 steps of 1 mm is the most a 16-bit depth PNG carries.
    RgbdFrame(depth=np.array([[0.0, 65.535]], np.float32), **base)
    with pytest.raises(MessageError, match=r"\[0, 65.535\] metres"):
        RgbdFrame(depth=np.array([[0.0, 65.6]], np.float32), **base)
    assert RgbdFrame(depth=np.ones((1, 2), np.float32), **base).rgb_encoding == "png"
    assert RgbdFrame(depth=np.ones((1, 2), np.float32), rgb_encoding="jpeg", **base)
    with pytest.raises(MessageError, match="rgb_encoding") as info:
        RgbdFrame(depth=np.ones((1, 2), np.float32), rgb_encoding="webp", **base)  # type: ignore[arg-type]
    assert info.value.field == "rgb_encoding"


def test_event_data_is_read_only():
    event = Event(seq=1, t_s=4.0, name="button.beep", data={"duration_s": 0.2})
    with pytest.raises(TypeError):
        event.data["duration_s"] = 1.0  # type: ignore[index]
    with pytest.raises(MessageError, match="name"):
        Event(seq=1, t_s=4.0, name="")


# --------------------------------------------------------------- constructors (issue 10)
VALID = {
    SiteState: dict(
        seq=3, t_s=1.25, q_rad=np.zeros(4), qd_rad_per_s=np.zeros(4), T_world_ee=POSE,
        gripper_opening_m=0.05, finger_force_n=np.array([1.0, 2.0]),
        wrist_wrench_n_nm=np.zeros(6), task_state={"fan.on": True}, executed_command_seq=1,
        executed_command_t_s=1.0, holding=False,
    ),
    Command: dict(
        seq=1, t_s=1.0, expires_s=2.0, T_world_ee_target=POSE, gripper_target_m=0.02,
        gripper_force_n=10.0, mode="move",
    ),
    CameraImage: dict(
        seq=1, t_s=0.0, camera="left", encoding="raw", pixels=np.zeros((2, 2, 3), np.uint8),
        data=b"",
    ),
    RgbdFrame: dict(
        seq=1, t_s=0.0, sensor="rgbd", rgb=np.zeros((2, 2, 3), np.uint8),
        depth=np.ones((2, 2), np.float32), K=np.array([[5.0, 0, 1], [0, 5.0, 1], [0, 0, 1]]),
        T_world_sensor=POSE,
    ),
    Event: dict(seq=1, t_s=0.0, name="x", data={"a": 1}),
}  # fmt: skip

anything = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.binary(max_size=4),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=6),
    st.lists(st.lists(st.integers(-3, 3), max_size=3), max_size=3),  # ragged
    st.dictionaries(st.text(max_size=3), st.floats(allow_nan=True), max_size=3),
    st.sampled_from(
        [
            np.array([np.nan, 1.0]),
            np.zeros((2, 2, 3), np.float32),
            np.zeros((0, 2, 3), np.uint8),
            np.zeros(4, np.int64),
            np.array(["a", "b"]),
            np.array([1, "x"], dtype=object),
            np.array(["move", "hold"]),
            np.float64(np.inf),
            np.int64(-1),
            np.bool_(True),
            SE3.identity((2,)),
            object(),
            {"": 1},
            {1: 2},
        ]
    ),
)


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(sorted(VALID, key=lambda c: c.kind)), st.data())
def test_constructors_only_raise_message_errors_and_hold_no_nan(cls, data):
    kwargs = dict(VALID[cls])
    for name in data.draw(st.lists(st.sampled_from(sorted(kwargs)), min_size=1, max_size=3)):
        kwargs[name] = data.draw(anything, label=name)
    try:
        msg = cls(**kwargs)
    except MessageError:
        return
    for name, v in vars(msg).items():
        if isinstance(v, SE3):
            v = v.wxyz_xyz
        if isinstance(v, float):
            assert math.isfinite(v), name
        if isinstance(v, np.ndarray) and v.dtype.kind == "f":
            assert np.all(np.isfinite(v)), name


def test_a_camera_image_declaring_a_huge_size_is_refused_before_decoding() -> None:
    # A PNG header that declares 40000 × 40000 RGB (4.8 GB decoded) in a few dozen bytes:
    # to_array must refuse it from the header, never hand it to OpenCV.
    import struct
    import zlib

    from teletwin.errors import MessageError
    from teletwin.link.messages import CameraImage

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    ihdr = struct.pack(">IIBBBBB", 40000, 40000, 8, 2, 0, 0, 0)
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
    img = CameraImage(seq=0, t_s=0.0, camera="left", encoding="png", data=png)
    with pytest.raises(MessageError, match="declares 40000×40000×3"):
        img.to_array()
    with pytest.raises(MessageError, match="bad magic"):  # a PNG said to be a JPEG
        CameraImage(seq=0, t_s=0.0, camera="left", encoding="jpeg", data=png)
