import json

import numpy as np
import pytest

from teletwin.perception.results import CylinderFit, PlaneFit, PrimitiveFit, SphereFit

COMMON = {"inliers": [True, False, True], "rms_m": 0.001, "iterations": 64}


def _all() -> list[PrimitiveFit]:
    return [
        SphereFit(center_m=[0, 0, 1], radius_m=0.1, center_sigma_m=[1e-4] * 3,
                  radius_sigma_m=1e-4, covariance=np.eye(4) * 1e-8, **COMMON),
        PlaneFit(normal=[0, 0, -1], d_m=1.0, normal_sigma=[1e-3] * 3, d_sigma_m=1e-4, **COMMON),
        CylinderFit(axis_point_m=[0, 0, 1], axis_direction=[0, 1, 0], radius_m=0.05,
                    axis_point_sigma_m=[1e-4] * 3, axis_direction_sigma=[1e-3] * 3,
                    radius_sigma_m=np.inf, n_fitted=2, warnings=["w"], **COMMON),
    ]  # fmt: skip


@pytest.mark.parametrize("fit", _all(), ids=lambda f: f.model)
def test_the_three_results_share_one_summary(fit: PrimitiveFit) -> None:
    d = fit.to_dict()
    params = list(fit.parameters())
    assert list(d) == ["model", *params, "inliers", "rms", "sigma", "points", "warnings"]
    assert d["model"] == fit.model and d["inliers"] == 2 == fit.n_inliers
    assert set(d["sigma"]) == set(params)  # type: ignore[arg-type]
    json.loads(json.dumps(d, allow_nan=False))  # strict JSON: an infinite σ is null
    assert fit.inliers.dtype == bool and not fit.inliers.flags.writeable
    for value, sigma in fit.parameters().values():
        for a in (value, sigma):
            assert not isinstance(a, np.ndarray) or not a.flags.writeable


def test_infinite_sigma_is_null_and_undetermined() -> None:
    cyl = _all()[2]
    d = cyl.to_dict()
    assert d["sigma"]["radius"] is None and not cyl.determined  # type: ignore[index]
    assert d["points"] == {"total": 3, "fitted": 2} and d["warnings"] == ["w"]
    assert all(f.determined for f in _all()[:2])
    assert _all()[0].to_dict()["center"] == [0.0, 0.0, 1.0]  # one spelling: center
