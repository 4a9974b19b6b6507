"""missions.grasp_force: the virtual grasp force from the pads' footprints on the twin's mesh.

The "twin's mesh" here is the seen half of a vertical cylinder (what one sensor on the −y
side fuses), so every width and force is a known number: K_series = 1200 N/m (2000 N/m pad
servo in series with a 3000 N/m contact), cap 15 N, pads 24 mm wide, 25 mm below and 45 mm
above the TCP.
"""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.errors import MissionError
from teletwin.missions.grasp_force import (
    GraspForce,
    felt_width_m,
    footprint_extent_m,
    turns_in_grip,
)

C = np.array([0.55, 0.05, 0.46])
Y = np.array([0.0, 1.0, 0.0])
PAD = {"pad_half_width_m": 0.012, "pad_below_m": 0.025, "pad_above_m": 0.045}
K_SERIES = 3000.0 * 2000.0 / 5000.0


def _seen_cylinder(radius_m: float, *, z0: float = 0.40, z1: float = 0.50) -> np.ndarray:
    """Points on the −y half of a cylinder about the vertical through C (the seen side)."""
    a = np.linspace(np.pi, 2 * np.pi, 181)  # −y half: sin(a) ≤ 0
    z = np.linspace(z0, z1, 41)
    aa, zz = np.meshgrid(a, z)
    return np.column_stack(
        [C[0] + radius_m * np.cos(aa).ravel(), C[1] + radius_m * np.sin(aa).ravel(), zz.ravel()]
    )


def _tap(vertices: np.ndarray, *, revolved: bool = True) -> GraspForce:
    return GraspForce(
        vertices, C, Y, revolved=revolved, stiffness_n_per_m=K_SERIES, force_cap_n=15.0, **PAD
    )


def _pads(gap_m: float, dz_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    mid = C + np.array([0.0, 0.0, dz_m])
    return mid + 0.5 * gap_m * Y, mid - 0.5 * gap_m * Y


def test_a_round_slice_is_mirrored_through_its_axis_a_flat_one_is_what_was_seen() -> None:
    v = _seen_cylinder(0.030)
    lo, hi = footprint_extent_m(v, C, Y, revolved=True, **PAD)  # type: ignore[misc]
    assert lo == pytest.approx(-0.030, abs=1e-4) and hi == pytest.approx(0.030, abs=1e-4)
    # unmirrored: from the near face to where the footprint's edge (12 mm) cuts the circle
    lo, hi = footprint_extent_m(v, C, Y, revolved=False, **PAD)  # type: ignore[misc]
    assert lo == pytest.approx(-0.030, abs=1e-4)
    assert hi == pytest.approx(-np.sqrt(0.030**2 - 0.012**2), abs=3e-4)
    # nothing in the footprint: no extent (the body entirely above the palm)
    assert footprint_extent_m(v + np.array([0, 0, 0.2]), C, Y, revolved=True, **PAD) is None


def test_the_force_is_the_series_stiffness_times_half_the_overlap_capped() -> None:
    tap = _tap(_seen_cylinder(0.030))
    # 60 mm wide, pads 50 mm apart: 5 mm each, 1200 N/m · 5 mm = 6 N
    assert tap.force_n(*_pads(0.050), 0.0) == pytest.approx(6.0, abs=0.02)
    # 40 mm apart: 10 mm each, 12 N; 20 mm apart: 20 mm each, 24 N, capped at 15 N
    assert tap.force_n(*_pads(0.040), 0.001) == pytest.approx(12.0, abs=0.02)
    assert tap.force_n(*_pads(0.020), 0.002) == pytest.approx(15.0)
    assert _tap(_seen_cylinder(0.030)).force_n(*_pads(0.065), 0.0) == 0.0  # open: not touching


def test_a_handle_beside_the_pads_is_not_felt_one_in_their_way_is() -> None:
    body = _seen_cylinder(0.030)
    beside = np.array([[C[0] + 0.04, C[1] - 0.045, C[2]]])  # 4 cm across the closing axis
    in_way = np.array([[C[0], C[1] - 0.040, C[2] + 0.01]])  # 1 cm out from the wall, on −y
    assert _tap(np.vstack([body, beside])).force_n(*_pads(0.050), 0.0) == pytest.approx(
        6.0, abs=0.02
    )
    # seen on −y and mirrored to +y (a round body): 80 mm wide, 15 mm each, capped
    assert _tap(np.vstack([body, in_way])).force_n(*_pads(0.050), 0.0) == pytest.approx(15.0)


def test_the_grasped_object_follows_the_hand_and_a_hand_off_it_feels_nothing() -> None:
    tap = _tap(_seen_cylinder(0.030))
    assert tap.force_n(*_pads(0.050), 0.0) == pytest.approx(6.0, abs=0.02)
    assert tap.force_n(*_pads(0.050, dz_m=0.065), 0.1) == pytest.approx(6.0, abs=0.02)  # lifted
    free = _tap(_seen_cylinder(0.030))
    assert free.force_n(*_pads(0.050, dz_m=0.065), 0.0) == 0.0  # never gripped: above it


def test_a_model_update_under_the_grip_moves_the_force_at_the_bound() -> None:
    tap = _tap(_seen_cylinder(0.030))
    pads = _pads(0.050)
    assert tap.force_n(*pads, 0.0) == pytest.approx(6.0, abs=0.02)
    tap.update(_seen_cylinder(0.0325))  # re-estimated 2.5 mm wider each side: 6 N → 9 N
    t = 1e-3 * np.arange(1, 601)
    f = np.array([tap.force_n(*pads, float(ti)) for ti in t])
    rates = np.abs(np.diff(np.r_[6.0, f])) / 1e-3
    assert rates.max() <= 10.0 * (1 + 1e-6)  # 10 N/s: never a step
    assert f[-1] == pytest.approx(9.0, abs=0.02)
    # 3 N at 10 N/s: there after 0.3 s (± one tick)
    reached = t[np.flatnonzero(np.abs(f - f[-1]) < 1e-9)[0]]
    assert reached == pytest.approx(0.3, abs=2e-3)
    assert tap.updates_in_contact == 1
    assert tap.max_model_rate_n_per_s == pytest.approx(10.0, rel=1e-6)


def test_an_update_with_the_hand_free_is_taken_at_once() -> None:
    tap = _tap(_seen_cylinder(0.030))
    assert tap.force_n(*_pads(0.095), 0.0) == 0.0
    tap.update(_seen_cylinder(0.0325))
    assert tap.force_n(*_pads(0.095), 0.001) == 0.0
    assert tap.force_n(*_pads(0.050), 0.002) == pytest.approx(9.0, abs=0.02)
    assert tap.updates_in_contact == 0 and tap.max_model_rate_n_per_s == 0.0


def test_bad_settings_are_refused() -> None:
    with pytest.raises(MissionError, match="stiffness_n_per_m, force_cap_n"):
        GraspForce(
            _seen_cylinder(0.03), C, Y, revolved=True, stiffness_n_per_m=0.0, force_cap_n=15.0,
            **PAD,
        )  # fmt: skip


def _seen_sheet() -> np.ndarray:
    """The seen face of an upright sheet through C at 45° to the closing axis, 4 cm wide."""
    u = np.linspace(-0.02, 0.02, 81)
    z = np.linspace(0.42, 0.48, 31)
    uu, zz = np.meshgrid(u, z)
    d = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    return C + uu.reshape(-1, 1) * d + (zz.reshape(-1, 1) - C[2]) * np.array([0.0, 0.0, 1.0])


def test_a_sheet_turns_in_the_grip_a_thicker_slice_does_not() -> None:
    sheet = _seen_sheet()
    seen = footprint_extent_m(sheet, C, Y, revolved=False, **PAD)
    assert seen is not None and seen[1] - seen[0] == pytest.approx(0.024, abs=1e-3)
    tap = GraspForce(
        sheet, C, Y, revolved=False, stiffness_n_per_m=K_SERIES, force_cap_n=15.0,
        turned_width_m=0.006, **PAD,
    )  # fmt: skip
    # turned to its 6 mm between pads closed to 0: 3 mm each, 1200 N/m · 3 mm = 3.6 N
    assert tap.force_n(*_pads(0.0), 0.0) == pytest.approx(3.6, abs=1e-6)
    # a slice that does not turn has its seen extent: the seen half of a neck, 2.5 mm deep
    # in the footprint, 1.25 mm a side at a closed grip, 1.5 N
    neck = _seen_cylinder(0.030)
    tap = _tap(neck, revolved=False)
    seen = footprint_extent_m(neck, C, Y, revolved=False, **PAD)
    assert seen is not None
    assert tap.force_n(*_pads(0.0), 0.0) == pytest.approx(K_SERIES * (seen[1] - seen[0]) / 2)
    assert K_SERIES * (seen[1] - seen[0]) / 2 == pytest.approx(1.5, abs=0.2)
    # which turns: a sheet (3 mm of 20 mm), not a neck seen as an arc (6 mm of 11 mm)
    assert turns_in_grip(0.003, 0.020) and not turns_in_grip(0.006, 0.011)
    # a round slice ignores it: mirrored, 60 mm
    tap = GraspForce(
        neck, C, Y, revolved=True, stiffness_n_per_m=K_SERIES, force_cap_n=15.0,
        turned_width_m=0.006, **PAD,
    )  # fmt: skip
    assert tap.force_n(*_pads(0.050), 0.0) == pytest.approx(6.0, abs=0.02)


def test_the_felt_width_is_the_opening_plus_each_pads_depth_in_the_object() -> None:
    # pads 61.4 mm apart, each pushing 1 N into a 3000 N/m contact: 1/3 mm into each side
    assert felt_width_m(0.0614, 1.0, 3000.0) == pytest.approx(0.0614 + 2 / 3000, abs=1e-12)
    assert felt_width_m(0.0, 0.0, 3000.0) == 0.0
    with pytest.raises(MissionError, match="object_stiffness_n_per_m > 0"):
        felt_width_m(0.05, 1.0, 0.0)
    with pytest.raises(MissionError, match="opening_m ≥ 0"):
        felt_width_m(float("nan"), 1.0, 3000.0)


def test_a_felt_width_replaces_the_seen_one_and_the_commanded_cap_holds() -> None:
    # the seen half of a 60 mm neck, mirrored: 60 mm; the gripper felt 64 mm
    tap = _tap(_seen_cylinder(0.030))
    pads = _pads(0.0577)  # 1 N each on 60 mm: 1200 N/m · 1.15 mm ≈ 1.4 N, capped at 1 N
    assert tap.force_n(*pads, 0.0, cap_n=1.0) == pytest.approx(1.0)
    tap.feel(0.064)
    assert tap.felt_width_m == 0.064
    # both models push the pads past the 1 N cap: the update changes nothing felt
    f = [tap.force_n(*pads, 1e-3 * k, cap_n=1.0) for k in range(1, 5)]
    assert f == pytest.approx([1.0] * 4)
    assert tap.updates_in_contact == 1 and tap.max_model_rate_n_per_s == 0.0
    # under the full cap: 1200 N/m · (64 − 50) / 2 mm = 8.4 N, not the seen 6 N
    assert tap.force_n(*_pads(0.050), 0.01) == pytest.approx(8.4, abs=1e-6)
    # a later mesh does not undo what the gripper measured
    tap.update(_seen_cylinder(0.029))
    assert tap.force_n(*_pads(0.050), 0.02) == pytest.approx(8.4, abs=1e-6)
    with pytest.raises(MissionError, match="width_m must be > 0"):
        tap.feel(0.0)


def test_a_felt_width_under_the_grip_moves_the_force_at_the_bound() -> None:
    tap = _tap(_seen_cylinder(0.030))
    pads = _pads(0.050)
    assert tap.force_n(*pads, 0.0) == pytest.approx(6.0, abs=0.02)
    tap.feel(0.065)  # 2.5 mm wider each side: 6 N → 9 N at 10 N/s
    f = np.array([tap.force_n(*pads, 1e-3 * k) for k in range(1, 601)])
    assert np.abs(np.diff(np.r_[6.0, f])).max() / 1e-3 <= 10.0 * (1 + 1e-6)
    assert f[-1] == pytest.approx(9.0, abs=1e-6)
    assert tap.max_model_rate_n_per_s == pytest.approx(10.0, rel=1e-6)
