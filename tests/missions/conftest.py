"""Shared fixtures of the mission tests: a whole recorded run, made once per test run."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest

from teletwin.missions import MissionSettings, run_missions

RecordedRun = Callable[[Sequence[str], int], tuple[Path, dict[str, Any]]]


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> RecordedRun:
    """``recorded_run(names, seed)`` → ``(out_dir, metrics)`` of
    ``run_missions(names, MissionSettings(seed=seed, record=True), out_dir=…)``, as
    ``teletwin demo`` runs them (figures in ``out_dir/NAME``, its ``session.mcap`` too).

    A whole mission costs 10–20 s of simulation, and several test modules judge the same run
    (one asserts the mission's outcome, another replays its recording): each (names, seed) is
    run once per test run. Under pytest-xdist the workers share it through a file lock in
    the run's common temporary folder. ``metrics`` is what the run wrote to metrics.json;
    the tests only read the folder and the metrics.
    """
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # one folder for every worker of this run

    def run(names: Sequence[str], seed: int) -> tuple[Path, dict[str, Any]]:
        out = root / f"recorded-{'+'.join(names)}-seed{seed}"
        done = out / "metrics.json"
        with (root / f"{out.name}.lock").open("w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
            if not done.exists():
                shutil.rmtree(out, ignore_errors=True)  # a run that raised half-way
                out.mkdir()
                run_missions(list(names), MissionSettings(seed=seed, record=True), out_dir=out)
        return out, json.loads(done.read_text())

    return run
