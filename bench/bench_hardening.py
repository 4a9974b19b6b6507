"""Every input surface attacked with bad input, before and after (issue: hardening).

``python -m bench hardening`` runs each ``bench/hardening/cases_<surface>.py`` against this
tree and, when ``TELETWIN_BASE_SRC`` names the ``src`` folder of an older checkout (e.g. one
made with ``git archive``), against that too, and writes ``bench/results/hardening.json``:
per surface, cases tried and how many were ok / clean error / traceback / hang / silent-wrong.
"""

from __future__ import annotations

import importlib
import json
import os
import pkgutil
import tempfile
from pathlib import Path

from bench.hardening.harness import Outcome, run_case, tally

HERE = Path(__file__).parent
SRC = HERE.parent / "src"


def _surfaces() -> list[str]:
    return sorted(
        m.name.removeprefix("cases_")
        for m in pkgutil.iter_modules([str(HERE / "hardening")])
        if m.name.startswith("cases_")
    )


def run(src: Path, surfaces: list[str] | None = None) -> dict[str, dict]:
    """Per surface: counts, and each case's outcome and message."""
    out: dict[str, dict] = {}
    for surface in surfaces or _surfaces():
        module = importlib.import_module(f"bench.hardening.cases_{surface}")
        with tempfile.TemporaryDirectory(prefix=f"teletwin-attack-{surface}-") as tmp:
            cases = module.cases(Path(tmp))
            results: list[tuple[str, Outcome, str]] = []
            for case in cases:
                outcome, msg = run_case(case, src=src, cwd=Path(tmp))
                results.append((case.name, outcome, msg))
                print(f"  {surface:12s} {outcome:12s} {case.name}", flush=True)
        out[surface] = {
            "counts": tally([o for _, o, _ in results]),
            "cases": [{"name": n, "outcome": o, "message": m} for n, o, m in results],
        }
    return out


def main(argv: list[str] | None = None) -> dict:
    surfaces = argv or None
    result: dict[str, dict] = {"after": run(SRC, surfaces)}
    base = os.environ.get("TELETWIN_BASE_SRC")
    if base:
        result["before"] = run(Path(base), surfaces)
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "hardening.json").write_text(json.dumps(result, indent=1))
    header = f"{'surface':14s} {'when':7s} tried  ok clean traceback hang silent_wrong"
    print(header)
    for when in ("before", "after"):
        for surface, r in result.get(when, {}).items():
            c = r["counts"]
            print(
                f"{surface:14s} {when:7s} {c['tried']:5d} {c['ok']:3d} {c['clean']:5d} "
                f"{c['traceback']:9d} {c['hang']:4d} {c['silent_wrong']:12d}"
            )
    return result


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
