"""master.tsdf_contact: penalty contact on a fused surface and bounded-rate model updates.

Fields are built from closed-form signed distances (a horizontal plane, solid below), so the
trilinear distance is exact inside the band and every force is a known number.
"""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.errors import MasterError
from teletwin.master.tsdf_contact import DEFAULT_MAX_RATE_N_PER_S, BlendedTsdfContact, tsdf_penalty
from teletwin.perception import TsdfField

K_N_PER_M = 1000.0
VOXEL = 0.002
MU = 0.016  # deep enough that every probe depth here is inside the band


def _plane(z0_m: float) -> TsdfField:
    """The surface z = z0 (solid below), on a 10 × 10 × 6 cm grid around the origin."""
    lo = np.array([-0.05, -0.05, -0.03])
    shape = (51, 51, 31)
    z = lo[2] + VOXEL * np.arange(shape[2])
    tsdf = np.broadcast_to(np.clip((z - z0_m) / MU, -1.0, 1.0), shape).astype(np.float32)
    return TsdfField(tsdf, np.ones(shape, np.float32), lo, VOXEL, MU, 1)


def test_penalty_is_stiffness_times_depth_along_the_normal() -> None:
    c = tsdf_penalty((0.003, -0.01, -0.002), 0.0, _plane(0.0), stiffness_n_per_m=K_N_PER_M)
    assert c.depth_m == pytest.approx(0.002, abs=1e-6)
    np.testing.assert_allclose(c.normal, [0.0, 0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(c.force_n, [0.0, 0.0, 2.0], atol=1e-3)
    # A 1 mm probe touches 1 mm earlier; above the surface, and outside the volume: nothing.
    assert tsdf_penalty(
        (0, 0, -0.002), 0.001, _plane(0.0), stiffness_n_per_m=K_N_PER_M
    ).depth_m == pytest.approx(0.003, abs=1e-6)
    assert tsdf_penalty((0, 0, 0.001), 0.0, _plane(0.0), stiffness_n_per_m=K_N_PER_M).depth_m == 0.0
    assert np.all(
        tsdf_penalty((1.0, 0, 0), 0.0, _plane(0.0), stiffness_n_per_m=K_N_PER_M).force_n == 0.0
    )


def _run(
    contact: BlendedTsdfContact, p, t0: float, seconds: float
) -> tuple[np.ndarray, np.ndarray]:
    t = t0 + 1e-3 * np.arange(1, round(seconds * 1e3) + 1)  # 1 kHz
    f = np.array([contact.force_n(p, float(ti))[2] for ti in t])
    return t, f


def test_a_surface_moved_under_a_still_probe_changes_force_at_the_bound() -> None:
    contact = BlendedTsdfContact(_plane(0.0), stiffness_n_per_m=K_N_PER_M)
    p = (0.0, 0.0, -0.002)
    _, before = _run(contact, p, 0.0, 0.01)
    assert before[-1] == pytest.approx(2.0, abs=1e-3)
    contact.update(_plane(0.005))  # re-estimated 5 mm higher: 2 N → 7 N
    t, f = _run(contact, p, 0.01, 0.7)
    rates = np.abs(np.diff(np.r_[before[-1], f])) / 1e-3
    assert rates.max() <= DEFAULT_MAX_RATE_N_PER_S * (1 + 1e-9)  # 10 N/s, never a step
    # 5 N at 10 N/s: there after 0.5 s (± one tick), monotone on the way.
    reached = t[np.flatnonzero(np.abs(f - 7.0) < 1e-6)[0]] - 0.01
    assert reached == pytest.approx(0.5, abs=2e-3)
    assert np.all(np.diff(f) >= -1e-12) and not contact.blending


def test_the_operator_motion_is_felt_at_once_during_a_blend() -> None:
    contact = BlendedTsdfContact(_plane(0.0), stiffness_n_per_m=K_N_PER_M)
    contact.force_n((0.0, 0.0, -0.002), 0.0)
    contact.update(_plane(0.005))
    f1 = contact.force_n((0.0, 0.0, -0.002), 0.1)[2]
    f2 = contact.force_n((0.0, 0.0, -0.003), 0.101)[2]  # pressed 1 mm deeper in one tick
    # Both models feel the extra millimetre (K · 1 mm = 1 N) at once; only the model part
    # (10 N/s · 1 ms = 0.01 N) is rate-bound.
    assert f2 - f1 == pytest.approx(1.0 + 0.01, abs=2e-3)


def test_a_free_probe_takes_the_new_model_at_once() -> None:
    contact = BlendedTsdfContact(_plane(0.0), stiffness_n_per_m=K_N_PER_M)
    contact.force_n((0.0, 0.0, 0.02), 0.0)
    contact.update(_plane(0.005))
    assert np.all(contact.force_n((0.0, 0.0, 0.02), 0.001) == 0.0)
    assert not contact.blending


def test_an_update_during_a_blend_starts_from_the_force_felt() -> None:
    contact = BlendedTsdfContact(_plane(0.0), stiffness_n_per_m=K_N_PER_M)
    p = (0.0, 0.0, -0.002)
    contact.force_n(p, 0.0)
    contact.update(_plane(0.005))
    _, f = _run(contact, p, 0.0, 0.2)  # 2 N → 4 N so far
    contact.update(_plane(-0.001))  # now 1 N
    _, g = _run(contact, p, 0.2, 0.5)
    rates = np.abs(np.diff(np.r_[f[-1], g])) / 1e-3
    assert rates.max() <= DEFAULT_MAX_RATE_N_PER_S * (1 + 1e-9)
    assert g[-1] == pytest.approx(1.0, abs=1e-6)  # 3 N at 10 N/s: done within 0.3 s


def test_bad_settings_and_time_running_backwards_are_refused() -> None:
    with pytest.raises(MasterError, match="max_rate_n_per_s"):
        BlendedTsdfContact(_plane(0.0), stiffness_n_per_m=K_N_PER_M, max_rate_n_per_s=0.0)
    contact = BlendedTsdfContact(_plane(0.0), stiffness_n_per_m=K_N_PER_M)
    contact.force_n((0, 0, 0), 1.0)
    with pytest.raises(MasterError, match="must not decrease"):
        contact.force_n((0, 0, 0), 0.5)
