"""Run folders: ``runs/<timestamp>/`` unless the user names one."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

__all__ = ["new_run_dir"]


def new_run_dir(out: str | Path | None, *, now: dt.datetime, root: str | Path = "runs") -> Path:
    """``out`` if given, else ``root/<YYYYmmdd-HHMMSS>`` (suffixed if it exists); created."""
    if out:
        path = Path(out)
    else:
        stamp = now.strftime("%Y%m%d-%H%M%S")
        path = Path(root) / stamp
        k = 1
        while path.exists():
            path = Path(root) / f"{stamp}-{k}"
            k += 1
    path.mkdir(parents=True, exist_ok=True)
    return path
