import numpy as np
import pytest

from teletwin.errors import FitError
from teletwin.perception.fit_rules import (
    CHUNK,
    check_extent,
    chunked,
    judge,
    subsample,
    unit_normals,
)


def test_subsample_is_seeded_sorted_and_only_for_large_clouds() -> None:
    assert subsample(100, 100, np.random.default_rng(0)) is None
    a = subsample(1000, 10, np.random.default_rng(1))
    b = subsample(1000, 10, np.random.default_rng(1))
    assert a is not None and b is not None and np.array_equal(a, b)
    assert len(np.unique(a)) == 10 and np.all(np.diff(a) > 0)


def test_chunked_residuals_cover_every_point_once() -> None:
    n = CHUNK + 5
    x = np.arange(n, dtype=np.float64) - n / 2
    assert np.array_equal(chunked(n, lambda sl: x[sl]), np.abs(x))


def test_judge_accepts_a_surface_and_refuses_a_chance_alignment() -> None:
    rng = np.random.default_rng(2)
    surface = np.concatenate([rng.normal(0, 0.001, 900), rng.uniform(-1, 1, 100)])
    inliers, warnings = judge("plane", surface, 0.003, 1.5, 500, True, 3, 900)
    assert inliers.sum() > 880 and warnings == ()
    # Shapeless points: 60 within 3 mm (what the best of 20,000 models collects) against 40
    # at 3–6 mm: λ = 41, chance ≈ 41 + √(2·41·ln 20000) + ln 20000 = 79.4, × 1.5 = 119 > 60.
    chance = np.concatenate([np.full(60, 0.001), np.full(40, 0.004), rng.uniform(0.01, 1, 900)])
    with pytest.raises(FitError, match=r"the best plane has 60 of 1000 points within 3 mm and "
                       r"40 at 3–6 mm; .* needs ≥ 119 inliers"):  # fmt: skip
        judge("plane", chance, 0.003, 1.5, 20_000, True, 3, 60)
    assert judge("plane", chance, 0.003, 0.0, 20_000, True, 3, 60)[0].sum() == 60  # option off
    _, w = judge("sphere", np.zeros(4), 0.003, 1.5, 64, False, 4, 4)
    assert w and w[0].startswith("undetermined: the fit kept 4 points for the sphere's 4")


def test_check_extent() -> None:
    check_extent(np.array([[0, 0, 0], [0.011, 0, 0]]), 0.005, "plane")  # 11 mm > 2 × 5 mm
    with pytest.raises(FitError, match=r"span 0\.009 m, less than twice the threshold"):
        check_extent(np.array([[0, 0, 0], [0.009, 0, 0]]), 0.005, "plane")


def test_unit_normals_scales_rows_and_marks_nan_and_zero_rows_unusable() -> None:
    raw = np.array([[0.0, 3.0, 4.0], [np.nan, 0.0, 1.0], [0.0, 0.0, 0.0], [1e-13, 0.0, 0.0]])
    got, ok = unit_normals(raw, 4, "plane")
    assert ok.tolist() == [True, False, False, False]
    assert got.tolist() == [[0.0, 0.6, 0.8], [0.0] * 3, [0.0] * 3, [0.0] * 3]
    with pytest.raises(FitError, match=r"normals must be \(3, 3\)"):
        unit_normals(raw, 3, "plane")
