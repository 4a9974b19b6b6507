"""Bad commands are rejected and counted; the arm holds its pose, never jumps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.clock import SimClock
from teletwin.scene import parse_scene
from teletwin.sim import ArmCommand, GripperCommand, ImpedanceGains, SimSite
from teletwin.sim.guard import GuardLimits, Verdict, Workspace, check_command, step_toward


@pytest.fixture(scope="module")
def scene():
    box = {"far": {"kind": "box", "position": [-1.5, 1.5, 0.1], "size": [0.1, 0.1, 0.1]}}
    return parse_scene({"name": "test", "objects": box})


def _tcp(site: SimSite) -> np.ndarray:
    return site.observe().T_world_tcp.translation()


BAD = [
    ArmCommand(stamp_s=0.0, p_world=[float("nan"), 0.0, 0.5]),
    ArmCommand(stamp_s=0.0, p_world=[0.5, 0.0, 0.5], pitch_rad=float("inf")),
    ArmCommand(stamp_s=0.0, p_world=[5.0, 0.0, 0.5]),  # far outside the workspace
    ArmCommand(stamp_s=0.0, gripper=GripperCommand("position", 0.5, 10.0)),  # > max opening
    ArmCommand(stamp_s=0.0, gripper=GripperCommand("force", 0.0, -3.0)),
    ArmCommand(stamp_s=0.0, gains=ImpedanceGains(stiffness_n_per_m=1e6)),
    ArmCommand(stamp_s=0.0, p_world="not a point"),  # type: ignore[arg-type]
    "a string is not a command",
]


def test_bad_commands_are_rejected_counted_and_the_arm_holds(scene) -> None:
    clock = SimClock()
    site = SimSite(scene, clock=clock)
    p0 = _tcp(site)
    for cmd in BAD:
        verdict = site.apply(cmd)
        assert not verdict.accepted, cmd
        assert verdict.reason
    clock.advance(0.5)
    site.step()
    obs = site.observe()
    assert obs.commands.rejected == len(BAD)
    assert obs.commands.accepted == 0
    assert np.linalg.norm(_tcp(site) - p0) < 0.001  # held within 1 mm


def test_old_and_expired_commands_are_dropped(scene) -> None:
    clock = SimClock()
    site = SimSite(scene, clock=clock)
    p0 = _tcp(site)
    assert site.apply(ArmCommand(stamp_s=1.0, p_world=p0)).accepted
    assert not site.apply(ArmCommand(stamp_s=0.5, p_world=p0 + np.array([0.05, 0, 0]))).accepted
    clock.advance(2.0)
    site.step()
    late = ArmCommand(stamp_s=1.5, p_world=p0 + np.array([0.05, 0, 0]), expires_s=1.9)
    assert site.apply(late).reason == "expired"


def test_watchdog_holds_when_the_command_expires(scene) -> None:
    clock = SimClock()
    site = SimSite(scene, clock=clock)
    p0 = _tcp(site)
    site.apply(ArmCommand(stamp_s=0.0, p_world=p0 + np.array([0.2, 0, 0]), expires_s=0.2))
    clock.advance(1.0)
    site.step()
    moved = _tcp(site)[0] - p0[0]
    # The anchor moves at <= 0.3 m/s for 0.2 s then stops: about 6 cm, far short of 20 cm.
    assert 0.03 < moved < 0.08


def test_step_command_is_rate_limited_not_a_jump(scene) -> None:
    clock = SimClock()
    site = SimSite(scene, clock=clock, limits=GuardLimits(max_speed_m_s=0.2))
    p0 = _tcp(site)
    site.apply(ArmCommand(stamp_s=0.0, p_world=p0 + np.array([0.0, 0.25, -0.1])))
    speeds = []
    prev = p0
    for _ in range(100):  # 2 s: the 0.27 m ramp takes 1.35 s
        clock.advance(0.02)
        site.step()
        p = _tcp(site)
        speeds.append(np.linalg.norm(p - prev) / 0.02)
        prev = p
    assert max(speeds) < 0.2 * 1.15  # 15 %: tracking lag catching up at the end of the ramp
    assert np.linalg.norm(prev - (p0 + np.array([0.0, 0.25, -0.1]))) < 0.005


def test_target_slightly_outside_is_clamped_onto_the_workspace(scene) -> None:
    clock = SimClock()
    site = SimSite(scene, clock=clock)
    ws: Workspace = site.workspace
    p = np.array([0.4, 0.0, -0.05])  # 7 cm below the floor margin
    verdict = site.apply(ArmCommand(stamp_s=0.0, p_world=p))
    assert verdict.accepted and verdict.clamped
    assert verdict.p_goal_world is not None
    assert verdict.p_goal_world[2] == pytest.approx(ws.box_min_world[2])
    assert site.observe().commands.clamped == 1


def test_workspace_clamp_keeps_the_wrist_in_reach(scene) -> None:
    spec = scene.robot
    ws = Workspace.from_robot(spec)
    far = spec.shoulder_world + np.array([2.0, 0.0, 0.0])
    p = ws.clamp(far, 0.0)
    wrist = p - np.array([spec.hand_m, 0.0, 0.0])
    assert np.linalg.norm(wrist - spec.shoulder_world) == pytest.approx(ws.wrist_max_m)


def test_step_toward_limits_the_step() -> None:
    out = step_toward(np.zeros(3), np.array([3.0, 4.0, 0.0]), 1.0)
    np.testing.assert_allclose(out, [0.6, 0.8, 0.0])
    np.testing.assert_allclose(step_toward(np.zeros(3), np.ones(3), 10.0), np.ones(3))
    assert math.isclose(float(np.linalg.norm(out)), 1.0)


# --------------------------------------------------------------- check_command never raises
def _check(cmd, scene, *, now_s=0.0, last_stamp_s=-math.inf):
    spec = scene.robot
    return check_command(
        cmd, spec, Workspace.from_robot(spec), GuardLimits(), now_s=now_s,
        last_stamp_s=last_stamp_s,
    )  # fmt: skip


NAN, INF = float("nan"), float("inf")
GOOD_P = (0.5, 0.0, 0.45)
MALFORMED = [
    # One wrong type or value in each field of ArmCommand and GripperCommand (issue 10:
    # 5 of these 23 raised from check_command, whose docstring says it never raises).
    {"stamp_s": None},
    {"stamp_s": "0.0"},
    {"stamp_s": [0.0, 1.0]},
    {"stamp_s": np.array([0.0, 1.0])},
    {"stamp_s": True},
    {"expires_s": None},
    {"expires_s": "never"},
    {"expires_s": NAN},
    {"expires_s": [INF]},
    {"pitch_rad": None},
    {"pitch_rad": "down"},
    {"pitch_rad": np.array([1.0, 2.0])},
    {"pitch_rad": 10**400},
    {"p_world": None},
    {"p_world": [True, False, True]},
    {"p_world": {"x": 0.5}},
    {"p_world": [0.5, 0.0, INF]},
    {"p_world": [10**400, 0.0, 0.45]},
    {"gripper": "open"},
    {"gripper": GripperCommand("grip", 0.05, 10.0)},  # type: ignore[arg-type]
    {"gripper": GripperCommand("position", None, 10.0)},  # type: ignore[arg-type]
    {"gripper": GripperCommand("position", 0.05, "hard")},  # type: ignore[arg-type]
    {"gripper": GripperCommand(["position"], 0.05, 10.0)},  # type: ignore[arg-type]
    {"gains": "stiff"},
    {"hold": "false"},  # a non-empty string is truthy: it must not mean hold
    {"hold": None},
]


@pytest.mark.parametrize("fields", MALFORMED, ids=[str(f)[:40] for f in MALFORMED])
def test_check_command_rejects_malformed_fields_without_raising(scene, fields) -> None:
    cmd = ArmCommand(**{"stamp_s": 0.0, "p_world": GOOD_P, **fields})
    verdict = _check(cmd, scene)
    assert not verdict.accepted
    assert verdict.reason
    assert verdict.p_goal_world is None


def test_check_command_accepts_the_well_formed_command(scene) -> None:
    # The same command, well-formed, as the control of the test above.
    verdict = _check(ArmCommand(stamp_s=0.0, p_world=GOOD_P, expires_s=INF), scene)
    assert verdict.accepted and verdict.p_goal_world is not None
    assert _check(ArmCommand(stamp_s=np.float64(1.0), hold=np.bool_(True)), scene).accepted


anything = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.binary(max_size=4),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.lists(st.integers(-(10**400), 10**400), min_size=3, max_size=3),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    st.builds(lambda: object()),
)
numbers = st.one_of(st.floats(-2.0, 2.0), anything)
grippers = st.one_of(
    st.none(),
    anything,
    st.builds(
        GripperCommand,
        mode=st.one_of(st.sampled_from(["position", "force"]), anything),
        opening_m=st.one_of(st.floats(0.0, 0.1), anything),
        force_n=st.one_of(st.floats(0.0, 20.0), anything),
    ),
)


@settings(max_examples=300, deadline=None)
@given(
    stamp_s=numbers,
    p_world=st.one_of(st.tuples(numbers, numbers, numbers), anything),
    pitch_rad=numbers,
    gripper=grippers,
    gains=st.one_of(st.none(), anything, st.just(ImpedanceGains())),
    hold=st.one_of(st.booleans(), anything),
    expires_s=st.one_of(st.floats(0.0, 10.0), anything),
)
def test_check_command_never_raises_and_never_accepts_nan_or_inf(
    scene, stamp_s, p_world, pitch_rad, gripper, gains, hold, expires_s
) -> None:
    cmd = ArmCommand(
        stamp_s=stamp_s, p_world=p_world, pitch_rad=pitch_rad, gripper=gripper, gains=gains,
        hold=hold, expires_s=expires_s,
    )  # fmt: skip
    verdict = _check(cmd, scene)
    assert isinstance(verdict, Verdict) and isinstance(verdict.reason, str)
    if not verdict.accepted:
        return
    # Only the expiry may be inf ("never"); nothing else the arm gets is NaN or inf.
    assert isinstance(cmd.hold, bool | np.bool_)
    assert math.isfinite(cmd.stamp_s) and math.isfinite(cmd.pitch_rad)
    assert not math.isnan(cmd.expires_s)
    if not cmd.hold:
        assert verdict.p_goal_world is not None
        assert np.all(np.isfinite(verdict.p_goal_world))
    if cmd.gripper is not None:
        assert math.isfinite(cmd.gripper.opening_m) and math.isfinite(cmd.gripper.force_n)


def test_rejection_reasons_are_a_bounded_set(scene) -> None:
    # Reasons are counted by text (SiteServer.rejected): a flood of targets at ever other
    # distances, or of other bad values, must not grow that counter without bound.
    far = {_check(ArmCommand(stamp_s=0.0, p_world=(x, 0.0, 0.5)), scene).reason for x in (3, 7)}
    bad_stamps = {_check(ArmCommand(stamp_s=v), scene).reason for v in ("a", None, NAN)}
    assert len(far) == 1 and len(bad_stamps) == 1
    assert "outside the workspace" in far.pop() and "stamp_s" in bad_stamps.pop()


@pytest.mark.parametrize(
    "bad",
    [
        ArmCommand(stamp_s=1e6, p_world=GOOD_P),  # far ahead of the site's clock
        ArmCommand(stamp_s=1e6, p_world=(NAN, 0.0, 0.45)),
        ArmCommand(stamp_s=1e6, p_world=(5.0, 0.0, 0.45)),  # far outside the workspace
    ],
)
def test_a_rejected_command_does_not_advance_the_sites_last_stamp(scene, bad) -> None:
    # Issue 10: a command stamped far ahead (or one that is rejected) must not make every
    # later command "out of order" and hold the arm forever.
    clock = SimClock()
    site = SimSite(scene, clock=clock)
    verdict = site.apply(bad)
    later = [site.apply(ArmCommand(stamp_s=0.01 * k, p_world=GOOD_P)) for k in range(100)]
    assert sum(v.accepted for v in later) == 100
    assert not verdict.accepted


def test_after_a_stall_a_fresh_command_is_not_taken_for_one_from_the_future(scene) -> None:
    # Issue 11: a site on the wall clock that was not scheduled for 2 s (a busy machine) has
    # physics 2 s behind its clock until its next step(); a command stamped now is fresh.
    clock = SimClock()
    site = SimSite(scene, clock=clock)
    clock.advance(2.0)  # no step: site.time_s is still 0
    assert site.time_s < 0.01
    assert site.apply(ArmCommand(stamp_s=1.99, p_world=GOOD_P)).accepted
    lead = GuardLimits().max_stamp_lead_s
    verdict = site.apply(ArmCommand(stamp_s=2.0 + lead + 0.01, p_world=GOOD_P))
    assert not verdict.accepted and "ahead of the site" in (verdict.reason or "")
