"""The foundation-stage main job: calibration of the smoke-lever and its run folder."""

import json
from pathlib import Path

import numpy as np

from teletwin.cli.main import main
from teletwin.missions import run_lever_calibration
from teletwin.scene import load_world


def test_calibration_brings_the_lever_back(tmp_path: Path) -> None:
    m = run_lever_calibration(
        load_world("smoke-lever"), rng=np.random.default_rng(0), out_dir=tmp_path
    )
    # Before: the paper's 4.5 cm along the line of sight; after: a few millimetres.
    assert 40 < m["error_before"]["along_mm"] < 50
    assert m["error_after"]["along_mm"] < 5 and m["error_after"]["across_mm"] < 1.5
    assert abs(m["error_after"]["yaw_deg"]) < 1.0
    for name in ("calibration.json", "overlay_before.png", "overlay_after.png"):
        assert (tmp_path / name).stat().st_size > 1000, name


def test_demo_writes_run_folder(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["demo", "--out", str(out), "--json"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["smoke-lever"]["converged"] is True
