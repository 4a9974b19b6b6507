"""The Marquardt solver: the compiled pose-only start against the Python loop, step for step."""

from dataclasses import replace

import numpy as np
import pytest

from teletwin.calibrate import Correspondence, MeasurementModel, simulate_clicks
from teletwin.calibrate.lm import Loss, levenberg_marquardt, levenberg_marquardt_poses
from teletwin.scene import load_world

POSE6 = [
    "lever.position.x",
    "lever.position.y",
    "lever.position.z",
    "lever.roll",
    "lever.pitch",
    "lever.yaw",
]


def _model(
    names: list[str], *, cameras: tuple[str, ...] = ("left", "right"), distorted: bool = False
) -> MeasurementModel:
    w = load_world("smoke-lever")
    scene = w.scene
    if distorted:  # every OpenCV lens term, so the compiled projection's distortion is used
        dist = np.array([-0.21, 0.08, 0.002, -0.001, -0.01])
        cams = {
            n: replace(c, intrinsics=replace(c.intrinsics, distortion=dist))
            for n, c in scene.cameras.items()
        }
        scene = replace(scene, cameras=cams, _cache={})
    truth = scene.with_offsets({"lever.position.x": 0.02, "lever.yaw": 0.03})
    corr = simulate_clicks(
        truth, cameras=list(cameras), features="lever.*", sigma_px=0.7,
        rng=np.random.default_rng(3),
    )  # fmt: skip
    points = list(corr.points)
    p = points[0]  # a gross mis-click, 50 px off: the Cauchy weights matter
    points[0] = Correspondence(p.camera, p.feature, (p.pixel[0] + 40.0, p.pixel[1] - 30.0), 0.7)
    return MeasurementModel(scene, points, names)


def _both(m: MeasurementModel, x0: np.ndarray, loss: Loss, bounded: bool):
    step = np.full(len(m.names), 1e-7)
    max_step = 100.0 * m.sigma_prior if bounded else None
    problem = m.pose_problem()
    assert problem is not None
    ref = levenberg_marquardt(
        m.whitened, x0, step=step, loss=loss, robust_scale=3.0, jacobian=m.jacobian,
        max_step=max_step,
    )  # fmt: skip
    got = levenberg_marquardt_poses(
        problem, x0, step=step, loss=loss, robust_scale=3.0, max_step=max_step
    )
    return ref, got


@pytest.mark.parametrize(
    ("cameras", "distorted", "loss", "bounded"),
    [
        (("left", "right"), False, "cauchy", True),
        (("left",), False, "cauchy", True),
        (("left", "right"), True, "cauchy", True),
        (("left", "right"), True, "linear", False),
        (("left",), False, "linear", True),
    ],
)
def test_compiled_start_takes_the_python_loops_steps(cameras, distorted, loss, bounded) -> None:
    m = _model(POSE6, cameras=cameras, distorted=distorted)
    rng = np.random.default_rng(5)
    for k in range(6):
        x0 = m.x0 + (0.0 if k == 0 else rng.normal(0.0, m.sigma_prior))
        ref, got = _both(m, x0, loss, bounded)
        # The same damping, weights and stopping rules: the same iterations and verdict,
        # and the estimate to rounding (the sums run in another order, ~1e-16 relative).
        assert (got.iterations, got.evaluations) == (ref.iterations, ref.evaluations)
        assert (got.converged, got.reason) == (ref.converged, ref.reason)
        np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-9)
        assert got.cost == pytest.approx(ref.cost, rel=1e-9)
        np.testing.assert_allclose(got.residuals, m.whitened(got.x), rtol=0, atol=1e-9)
        assert ref.iterations >= 3  # a real solve from an offset start, not a no-op


def test_compiled_start_with_an_unobserved_objects_column() -> None:
    # fan.position.x moves no clicked point: its column is zero in both, the system is
    # singular, and both loops say so the same way.
    m = _model([*POSE6, "fan.position.x"])
    ref, got = _both(m, m.x0, "cauchy", True)
    assert (got.iterations, got.reason) == (ref.iterations, ref.reason)
    assert got.converged == ref.converged
    np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-9)


def test_compiled_start_refuses_a_non_finite_start_as_the_python_loop_does() -> None:
    m = _model(POSE6)
    x0 = m.x0.copy()
    x0[2] = np.nan
    ref, got = _both(m, x0, "cauchy", True)
    assert got.reason == ref.reason == "residuals not finite at the start"
    assert not got.converged and got.cost == np.inf and got.iterations == 0


def test_pose_problem_only_for_pose_parameters() -> None:
    assert _model(POSE6).pose_problem() is not None
    # A shape parameter is differenced through the drawing procedure: no compiled path.
    assert _model([*POSE6, "lever.length"]).pose_problem() is None


def test_pose_problem_rows_keep_the_chosen_points() -> None:
    m = _model(POSE6)
    problem = m.pose_problem()
    assert problem is not None
    keep = np.ones(len(m.points), dtype=bool)
    keep[0] = False  # the mis-click
    sub = problem.rows(keep)
    res = levenberg_marquardt_poses(sub, m.x0, step=np.full(6, 1e-7))
    np.testing.assert_allclose(res.residuals, m.whitened(res.x)[np.repeat(keep, 2)], atol=1e-9)
    # Without the mis-click the clean points fit to their 0.7 px sigma (RMS whitened ≲ 2).
    assert np.sqrt(np.mean(res.residuals**2)) < 2.0
