"""Attacks on ``teletwin clicks`` and ``teletwin calibrate`` (issue 10 §3, "Calibration that
lies", bad correspondence files, ``--sigma-px`` and ``--starts``).

The correspondences are 17 simulated clicks on the lever of the built-in smoke-lever world
(both cameras, 0.5 px), made once with this tree's library: they are input data, the same
for every tree under test. A calibration that must be refused (all clicks at one pixel,
an unobserved parameter, clicks in a 3 px blob) and exits 0, or writes its scene to
``--out`` without ``--force``, is silent-wrong.
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bench.hardening.harness import Case

__all__ = ["cases"]

POSE = "lever.position.x,lever.position.y,lever.position.z,lever.yaw"
Check = Callable[[subprocess.CompletedProcess[str]], bool]


def _clicks() -> dict[str, Any]:
    from teletwin.calibrate import simulate_clicks
    from teletwin.scene import load_world

    corr = simulate_clicks(
        load_world("smoke-lever").true_scene(),
        cameras=["left", "right"],
        features="lever.*",
        sigma_px=0.5,
        rng=np.random.default_rng(0),
    )
    return corr.to_json()


def _err_names(*words: str, absent: Path | None = None) -> Check:
    """The last stderr line names ``words``; ``absent`` (a written scene) does not exist."""

    def check(proc: subprocess.CompletedProcess[str]) -> bool:
        lines = proc.stderr.strip().splitlines()
        named = bool(lines) and all(w in lines[-1] for w in words) and len(lines[-1]) < 600
        return named and (absent is None or not absent.exists())

    return check


def _written(path: Path, *words: str) -> Check:
    def check(proc: subprocess.CompletedProcess[str]) -> bool:
        return path.is_file() and all(w in proc.stdout for w in words)

    return check


def _json(tmp: Path, name: str, data: Any) -> str:
    path = tmp / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return str(path)


def _option_cases(tmp: Path, corr: str) -> list[Case]:
    out: list[Case] = []
    for v in ("-1", "0", "nan", "inf", "-inf", "1e400", "half"):
        o = tmp / f"sig{len(out)}.json"
        out.append(
            Case(
                f"clicks --sigma-px {v}",
                ("clicks", "smoke-lever", f"--sigma-px={v}", "-o", str(o)),
                check=_err_names("--sigma-px", absent=o),
            )
        )
    out.append(
        Case(
            "clicks --sigma-px 0.5",
            ("clicks", "smoke-lever", "--sigma-px", "0.5", "-o", str(tmp / "ok.json")),
            expect="ok",
            check=_written(tmp / "ok.json", "simulated clicks"),
        )
    )
    for v in ("1000000", "0", "-3", "1e3", "eight"):
        out.append(
            Case(
                f"calibrate --starts {v}",
                ("calibrate", "smoke-lever", corr, "--estimate", POSE, f"--starts={v}"),
                check=_err_names("--starts"),
                timeout_s=60.0,
            )
        )
    return out


def _file_cases(tmp: Path, clicks: dict[str, Any]) -> list[Case]:
    point = json.dumps(clicks["points"][0])
    u = str(clicks["points"][0]["pixel"][0])
    typo = [dict(p) for p in clicks["points"]]
    typo[3]["sigma"] = typo[3].pop("sigma_px")

    def one(text: str) -> str:
        return '{"points": [' + text + "]}"

    files: list[tuple[str, Any, tuple[str, ...]]] = [
        ("'sigma' for 'sigma_px'", {**clicks, "points": typo}, ("sigma", "sigma_px")),
        (
            "'estimates' for 'estimate'",
            {"points": clicks["points"], "estimates": ["lever.yaw"]},
            ("estimates",),
        ),
        (
            "'pixels' for 'pixel'",
            {"points": [{**clicks["points"][0], "pixels": [1, 2]}]},
            ("pixels",),
        ),
        (
            "sigma_px Infinity",
            one(point.replace('"sigma_px": 0.5', '"sigma_px": Infinity')),
            ("sigma_px",),
        ),
        (
            "sigma_px '0.5'",
            one(point.replace('"sigma_px": 0.5', '"sigma_px": "0.5"')),
            ("sigma_px",),
        ),
        ("pixel with 5000 digits", one(point.replace(u, "9" * 5000)), ("digits",)),
        (
            "array nested 100,000 deep",
            '{"points": ' + "[" * 100_000 + "]" * 100_000 + "}",
            ("nested",),
        ),
        ("non-UTF-8 bytes", None, ("UTF-8",)),
        ("truncated JSON", '{"points": [' + point, ("JSON",)),
        ("pixel NaN", one(point.replace(u, "NaN")), ("not finite",)),
    ]
    out: list[Case] = []
    for i, (name, data, words) in enumerate(files):
        path = tmp / f"corr{i}.json"
        if data is None:
            path.write_bytes(b'\xff\xfe{"points": []}')
        else:
            _json(tmp, path.name, data)
        out.append(
            Case(
                f"calibrate file: {name}",
                ("calibrate", "smoke-lever", str(path), "--estimate", POSE),
                check=_err_names(str(path), *words),
            )
        )
    return out


def _lying_cases(tmp: Path, clicks: dict[str, Any]) -> list[Case]:
    pts = clicks["points"]
    rng = np.random.default_rng(1)
    variants: dict[str, list[dict[str, Any]]] = {
        "all 17 clicks at one pixel": [{**p, "pixel": [300.0, 200.0]} for p in pts],
        "clicks in a 3 px blob": [
            {**p, "pixel": (rng.normal([300.0, 200.0], 3.0)).round(3).tolist()} for p in pts
        ],
        "clicks on one vertical line": [{**p, "pixel": [300.0, p["pixel"][1]]} for p in pts],
    }
    out: list[Case] = []
    for name, points in variants.items():
        path = _json(tmp, f"lie{len(out)}.json", {"points": points})
        cal = tmp / f"cal{len(out)}"
        out.append(
            Case(
                f"calibrate: {name}",
                ("calibrate", "smoke-lever", path, "--estimate", POSE, "--out", str(cal)),
                check=_err_names(absent=cal / "scene.yaml"),
            )
        )
    corr = _json(tmp, "good.json", clicks)
    cal = tmp / "cal-fan"
    out.append(
        Case(
            "calibrate: an unobserved parameter (fan.position.x)",
            (
                "calibrate",
                "smoke-lever",
                corr,
                "--estimate",
                f"{POSE},fan.position.x",
                "--out",
                str(cal),
            ),
            check=_err_names("fan.position.x", absent=cal / "scene.yaml"),
        )
    )
    cal = tmp / "cal-size"
    out.append(
        Case(
            "calibrate: lever pose and every size from one camera",
            (
                "calibrate",
                "smoke-lever",
                _json(tmp, "left.json", {"points": [p for p in pts if p["camera"] == "left"]}),
                "--estimate",
                f"{POSE},lever.size.x,lever.size.y,lever.size.z,lever.length",
                "--out",
                str(cal),
            ),
            check=_err_names(absent=cal / "scene.yaml"),
        )
    )
    cal = tmp / "cal-good"
    out.append(
        Case(
            "calibrate: 17 good clicks",
            ("calibrate", "smoke-lever", corr, "--estimate", POSE, "--out", str(cal)),
            expect="ok",
            check=_written(cal / "scene.yaml", "lever.position.x"),
        )
    )
    out.append(
        Case(
            "calibrate: too few points",
            (
                "calibrate",
                "smoke-lever",
                _json(tmp, "one.json", {"points": pts[:1]}),
                "--estimate",
                POSE,
            ),
            check=_err_names("more point"),
        )
    )
    out.append(
        Case(
            "calibrate: an unknown parameter",
            ("calibrate", "smoke-lever", corr, "--estimate", "lever.yawn"),
            check=_err_names("lever.yawn", "lever.yaw"),
        )
    )
    return out


def cases(tmp: Path) -> list[Case]:
    clicks = _clicks()
    corr = _json(tmp, "corr.json", clicks)
    return _option_cases(tmp, corr) + _file_cases(tmp, clicks) + _lying_cases(tmp, clicks)
