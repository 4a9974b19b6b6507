import numpy as np
import pytest

from teletwin.errors import PerceptionError
from teletwin.geometry import SE3, SO3
from teletwin.perception.reconstruct import ball_estimate, parameter_updates
from teletwin.perception.results import SphereFit


def _fit() -> SphereFit:
    cov = np.diag([1e-8, 4e-8, 9e-8, 1e-10])
    cov[0, 3] = cov[3, 0] = 5e-10
    return SphereFit(
        center_m=np.array([0.1, 0.0, 0.8]),
        radius_m=0.035,
        center_sigma_m=np.sqrt(np.diag(cov)[:3]),
        radius_sigma_m=1e-5,
        covariance=cov,
        inliers=np.ones(10, dtype=bool),
        rms_m=0.002,
        iterations=64,
    )


def test_center_and_covariance_move_to_the_world() -> None:
    # Sensor rotated 90° about world z and lifted 1 m: sensor x → world y.
    T = SE3.from_rotation_and_translation(SO3.from_rpy_radians(0.0, 0.0, np.pi / 2), [0, 0, 1.0])
    est = ball_estimate(_fit(), T)
    assert np.allclose(est.center_world_m, T.apply(np.array([0.1, 0.0, 0.8])))
    # σ_x (0.1 mm) and σ_y (0.2 mm) swap; σ_z stays 0.3 mm; the radius is frame-free.
    assert np.allclose(est.center_sigma_world_m, [2e-4, 1e-4, 3e-4])
    assert est.radius_m == 0.035 and est.radius_sigma_m == 1e-5
    assert est.covariance_world[1, 3] == pytest.approx(5e-10)  # x–r moved to y–r
    assert est.n_inliers == 10


def test_parameter_updates_use_the_scene_names() -> None:
    est = ball_estimate(_fit(), SE3.identity())
    up = parameter_updates(est)
    assert set(up) == {"ball.position.x", "ball.position.y", "ball.position.z", "ball.radius"}
    assert up["ball.position.z"] == {"value": pytest.approx(0.8), "sigma": pytest.approx(3e-4)}
    assert up["ball.radius"]["value"] == 0.035
    assert set(parameter_updates(est, name="red_ball")) >= {"red_ball.radius"}
    with pytest.raises(PerceptionError, match="without dots"):
        parameter_updates(est, name="a.b")
