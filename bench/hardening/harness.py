"""Run attack cases against a source tree and classify the outcomes."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

__all__ = ["OUTCOMES", "Case", "Outcome", "run_case", "tally"]

Outcome = Literal["ok", "clean", "traceback", "hang", "silent_wrong"]
OUTCOMES: tuple[Outcome, ...] = ("ok", "clean", "traceback", "hang", "silent_wrong")


@dataclass(frozen=True)
class Case:
    """One attack.

    Either ``argv`` (a ``teletwin`` command line, run as a subprocess) or ``call`` (an
    in-process function returning an :data:`Outcome`, for decoders and loops) is set.

    Attributes:
        name: short label.
        argv: the command's arguments after ``teletwin``.
        expect: ``"error"`` if the right answer is a clean refusal, ``"ok"`` if a result.
        check: for ``expect="ok"``: does the completed process carry a correct result?
            For ``expect="error"``: does the one-line message name the right thing?
        timeout_s: a case running longer is a hang.
        stdin: bytes fed to the command.
        call: in-process case.
    """

    name: str
    argv: tuple[str, ...] = ()
    expect: Literal["ok", "error"] = "error"
    check: Callable[[subprocess.CompletedProcess[str]], bool] | None = None
    timeout_s: float = 60.0
    stdin: str | None = None
    call: Callable[[], Outcome] | None = None
    env: dict[str, str] = field(default_factory=dict)


def run_case(case: Case, *, src: Path, cwd: Path) -> tuple[Outcome, str]:
    """Run ``case`` with ``src`` first on the import path; (outcome, first stderr line)."""
    if case.call is not None:
        os.environ["TELETWIN_ATTACK_SRC"] = str(src)  # a call may run its attack under src
        try:
            return case.call(), ""
        except Exception as exc:  # an escaping non-project exception is the defect measured
            return "traceback", f"{type(exc).__name__}: {exc}"[:200]
    env = {**os.environ, "PYTHONPATH": str(src), "MUJOCO_GL": "egl", **case.env}
    cmd = [sys.executable, "-c", "import sys; from teletwin.cli.main import main; sys.exit(main())"]
    t0 = time.monotonic()
    try:
        proc = subprocess.run(
            [*cmd, *case.argv],
            cwd=cwd,
            env=env,
            input=case.stdin,
            capture_output=True,
            text=True,
            errors="replace",
            timeout=case.timeout_s,
        )
    except subprocess.TimeoutExpired:
        return "hang", f"> {case.timeout_s:.0f} s"
    del t0
    err = proc.stderr.strip()
    first = err.splitlines()[-1] if err else ""
    if "Traceback (most recent call last)" in err:
        return "traceback", first[:200]
    if proc.returncode == 0:
        if case.expect == "error":
            return "silent_wrong", "exit 0"
        ok = case.check is None or case.check(proc)
        return ("ok" if ok else "silent_wrong"), first[:200]
    if case.expect == "ok":
        return "silent_wrong", first[:200]
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if lines and lines[0].startswith("usage:"):  # argparse: a usage block, then "prog: error: …"
        errors = [i for i, ln in enumerate(lines) if ": error:" in ln]
        lines = lines[errors[0] :] if errors else lines
    one_line = len(lines) <= 1 and proc.returncode != 0
    named = case.check is None or case.check(proc)
    return ("clean" if one_line and named else "silent_wrong"), first[:200]


def tally(outcomes: list[Outcome]) -> dict[str, int]:
    """Counts by outcome, every outcome present."""
    c = Counter(outcomes)
    return {"tried": len(outcomes), **{o: c.get(o, 0) for o in OUTCOMES}}
