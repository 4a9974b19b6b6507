"""Attacks on ``teletwin demo`` (issue 10 §3 options, §5 what the demo prints).

Bad values of every option are refused before any work, in one line that names the option
and what would be valid. Two real runs (smoke-lever only, ~20 s each on this machine) check
what the demo says: with ``--no-calibration`` it must not claim a calibration, a lever at
rest must not read "-0°", and no stage line may carry the run's total time as its own; a
normal run must exit 0 with its run folder written.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from bench.hardening.harness import Case, Outcome

__all__ = ["cases"]

Check = Callable[[subprocess.CompletedProcess[str]], bool]
RUN_TIMEOUT_S = 180.0


def _names(*words: str) -> Check:
    """The last stderr line names every one of ``words`` and is short."""

    def check(proc: subprocess.CompletedProcess[str]) -> bool:
        lines = proc.stderr.strip().splitlines()
        return bool(lines) and all(w in lines[-1] for w in words) and len(lines[-1]) < 300

    return check


def _bad(name: str, argv: tuple[str, ...], *words: str, timeout_s: float = 30.0) -> Case:
    # smoke-lever only: an option a tree wrongly accepts then costs one mission, not two
    return Case(name, ("demo", "--mission", "smoke-lever", *argv), check=_names(*words),
                timeout_s=timeout_s)  # fmt: skip


def _option_cases(tmp: Path) -> list[Case]:
    out: list[Case] = [
        Case("--mission moon", ("demo", "--mission", "moon"), check=_names("moon", "smoke-lever")),
        Case("--mission ''", ("demo", "--mission", ""), check=_names("--mission", "smoke-lever")),
        Case("unknown option --fast", ("demo", "--fast"), check=_names("--fast")),
        Case("--mode fly", ("demo", "--mode", "fly"), check=_names("fly", "rehearse")),
    ]
    for v in ("-1", "31", "nan", "inf", "-inf", "1e400", "soon", ""):
        out.append(_bad(f"--delay {v!r}", (f"--delay={v}",), "delay"))
    for v in ("-1", "80", "nan", "thick"):
        out.append(_bad(f"--smoke {v!r}", (f"--smoke={v}",), "smoke"))
    for v in ("0", "-1", "2.5", "many"):
        out.append(_bad(f"--trials {v!r}", (f"--trials={v}",), "trials"))
    # a million trials is a hang unless bounded
    out.append(_bad("--trials 1000000", ("--trials=1000000",), "trials", timeout_s=20.0))
    for v in ("-5", "1.5", "seven"):
        out.append(_bad(f"--seed {v!r}", (f"--seed={v}",), "seed"))
    taken = tmp / "taken.txt"
    taken.write_text("a file, not a folder\n")
    out.append(_bad("--out onto a file", ("--out", str(taken)), "taken.txt"))
    out.append(_bad("--out under a file", ("--out", str(taken / "run")), "taken.txt"))
    out.append(_bad("--json with a bad delay", ("--json", "--delay=-2"), "delay"))
    return out


def _run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str] | None:
    src = os.environ.get("TELETWIN_ATTACK_SRC", str(Path(__file__).resolve().parents[2] / "src"))
    env = {**os.environ, "PYTHONPATH": src, "MUJOCO_GL": "egl"}
    code = "import sys; from teletwin.cli.main import main; sys.exit(main())"
    try:
        return subprocess.run(
            [sys.executable, "-c", code, *argv],
            cwd=cwd,
            env=env,
            capture_output=True,
            text=True,
            errors="replace",
            timeout=RUN_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return None


def _uncalibrated(tmp: Path) -> Callable[[], Outcome]:
    """``--no-calibration``: the mission fails (the design data's 4.5 cm error) and the demo
    says so truthfully."""

    def call() -> Outcome:
        out = tmp / "nocal"
        proc = _run(
            ["demo", "--mission", "smoke-lever", "--no-calibration", "--out", str(out)], tmp
        )
        if proc is None:
            return "hang"
        if "Traceback (most recent call last)" in proc.stderr:
            return "traceback"
        text = proc.stdout
        claims_calibration = "after calibration" in text
        signed_zero = re.search(r"-0°", text) is not None
        # a stage line ending in a time is read as that stage's duration
        stage_with_total = any(
            re.search(r"fan button.*\d+\.\d+ s\s*$", ln) for ln in proc.stderr.splitlines()
        )
        truthful = (
            proc.returncode == 1
            and "FAILED" in text
            and not claims_calibration
            and not signed_zero
            and not stage_with_total
        )
        return "ok" if truthful else "silent_wrong"

    return call


def _normal_run(tmp: Path) -> Callable[[], Outcome]:
    def call() -> Outcome:
        out = tmp / "ok"
        proc = _run(["demo", "--mission", "smoke-lever", "--json", "--out", str(out)], tmp)
        if proc is None:
            return "hang"
        if "Traceback (most recent call last)" in proc.stderr:
            return "traceback"
        try:
            summary = json.loads(proc.stdout)
            metrics = json.loads((out / "metrics.json").read_text())
        except (ValueError, OSError):
            return "silent_wrong"
        good = (
            proc.returncode == 0
            and summary.get("success") is True
            and metrics["smoke-lever"]["success"] is True
            and (out / "report.html").is_file()
        )
        return "ok" if good else "silent_wrong"

    return call


def cases(tmp: Path) -> list[Case]:
    return [
        *_option_cases(tmp),
        Case("real run: --no-calibration says what is true", call=_uncalibrated(tmp)),
        Case("real run: smoke-lever --json", call=_normal_run(tmp)),
    ]
