"""Attacks on the options every command shares (issue 10 §3 options, start-up, §5 newcomer).

``--seed`` out of range in each command that takes one; ``-o`` into a missing folder, onto a
folder or with an extension the command cannot write; ``--out`` onto a file; a reader that goes
away (``| head -1``, a ``call`` case: an argv case cannot pipe); ``--help`` of every command
must give each option a help text that names its default; ``site capture`` must write the
files ``perceive`` and ``fit`` read; ``site info`` must count what it lists. ``demo``'s own
options (its ``--seed`` and ``--out`` too) are the ``demo`` surface's.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench.hardening.harness import Case, Outcome

__all__ = ["cases"]

Check = Callable[[subprocess.CompletedProcess[str]], bool]
ROOT = Path(__file__).resolve().parents[2]
_CODE = "import sys; from teletwin.cli.main import main; sys.exit(main())"


def _names(*words: str) -> Check:
    """The last stderr line names every one of ``words`` and is short."""

    def check(proc: subprocess.CompletedProcess[str]) -> bool:
        lines = proc.stderr.strip().splitlines()
        return bool(lines) and all(w in lines[-1] for w in words) and len(lines[-1]) < 300

    return check


def _files(tmp: Path) -> dict[str, Path]:
    """A small valid cloud and RGB-D frame, so a command gets as far as its options' use."""
    rng = np.random.default_rng(0)
    d = rng.normal(size=(400, 3))
    pts = 0.035 * d / np.linalg.norm(d, axis=1, keepdims=True) + [0.0, 0.0, 0.8]
    cloud = tmp / "ball.xyz"
    np.savetxt(cloud, pts)
    h, w = 48, 64
    rgb = np.full((h, w, 3), 40, np.uint8)
    rgb[20:28, 28:36] = (220, 20, 20)
    frame = tmp / "frame.npz"
    K = np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])
    np.savez(frame, rgb=rgb, depth=np.full((h, w), 0.8, np.float32), K=K)
    taken = tmp / "taken.txt"
    taken.write_text("a file, not a folder\n")
    corr = tmp / "corr.json"  # real clicks (this tree's), so calibrate gets to its --out
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    clicks = ("clicks", "smoke-lever", "--features", "lever.*", "--estimate", "lever.yaw", "-o",
              str(corr))  # fmt: skip
    subprocess.run([sys.executable, "-c", _CODE, *clicks], env=env, check=True,
                   capture_output=True, timeout=120)  # fmt: skip
    return {"cloud": cloud, "frame": frame, "taken": taken, "corr": corr}


def _seed_cases(f: dict[str, Path], tmp: Path) -> list[Case]:
    commands = {
        "clicks": ("clicks", "smoke-lever", "-o", str(tmp / "seeded.json")),
        "calibrate": ("calibrate", "smoke-lever", str(f["corr"])),
        "site render": ("site", "render", "smoke-lever", "-o", str(tmp / "seeded.png")),
        "fit": ("fit", "sphere", str(f["cloud"])),
        "perceive": ("perceive", str(f["frame"])),
        "console": ("console", "--port", "0"),
    }
    out = []
    for name, argv in commands.items():
        for v in ("-5", "2.5"):
            out.append(Case(f"{name} --seed {v}", (*argv, f"--seed={v}"), check=_names("seed")))
    return out


def _exists(path: Path) -> Check:
    return lambda proc: path.is_file() and path.stat().st_size > 0


def _output_cases(f: dict[str, Path], tmp: Path) -> list[Case]:
    taken = str(f["taken"])
    deep_json, deep_png = tmp / "new" / "a" / "corr.json", tmp / "new" / "b" / "left.png"
    return [
        Case("clicks -o into a missing folder", ("clicks", "smoke-lever", "-o", str(deep_json)),
             expect="ok", check=_exists(deep_json)),
        Case("clicks -o onto a folder", ("clicks", "smoke-lever", "-o", str(tmp)),
             check=_names("-o", "folder")),
        Case("clicks -o under a file", ("clicks", "smoke-lever", "-o", f"{taken}/c.json"),
             check=_names("-o", "taken.txt")),
        Case("site render -o into a missing folder",
             ("site", "render", "smoke-lever", "-o", str(deep_png)),
             expect="ok", check=_exists(deep_png)),
        Case("site render -o onto a folder", ("site", "render", "smoke-lever", "-o", str(tmp)),
             check=_names("-o", "folder")),
        Case("site render -o x.txt", ("site", "render", "smoke-lever", "-o", "x.txt"),
             check=_names("-o", ".png")),
        Case("site render --smoke -1", ("site", "render", "smoke-lever", "-o", "s.png",
                                         "--smoke=-1"), check=_names("smoke")),
        Case("site render --smoke nan", ("site", "render", "smoke-lever", "-o", "s.png",
                                          "--smoke=nan"), check=_names("smoke")),
        Case("calibrate --out onto a file",
             ("calibrate", "smoke-lever", str(f["corr"]), "--out", taken),
             check=_names("--out", "taken.txt")),
        Case("calibrate --out under a file",
             ("calibrate", "smoke-lever", str(f["corr"]), "--out", f"{taken}/cal"),
             check=_names("--out", "taken.txt")),
        Case("no command", (), check=_names("COMMAND")),
        Case("unknown command", ("fly",), check=_names("fly")),
        Case("site without a site command", ("site",), check=_names("required")),
    ]  # fmt: skip


def _help_entries(text: str) -> list[tuple[list[str], bool, str]]:
    """(option names, takes a value, help text) of each entry under ``options:``."""
    entries: list[tuple[list[str], bool, str]] = []
    for line in text.split("\noptions:\n", 1)[-1].splitlines():
        if not line.strip():
            break
        if line.startswith("  -"):
            sig, _, rest = line.strip().partition("  ")
            parts = sig.split(", ")
            entries.append(([p.split()[0] for p in parts], " " in parts[0], rest.strip()))
        elif entries:
            names, takes_value, rest = entries[-1]
            entries[-1] = (names, takes_value, f"{rest} {line.strip()}".strip())
    return entries


def _help_names_defaults(proc: subprocess.CompletedProcess[str]) -> bool:
    """Every option of a ``--help`` has a text, and it names the option's default unless
    the option is a flag (takes no value) or required (outside ``[...]`` in the usage)."""
    text = proc.stdout
    if not text.startswith("usage:") or "\noptions:\n" not in text:
        return False
    usage = " ".join(text.split("\n\n")[0].split())
    for names, takes_value, help_text in _help_entries(text):
        if "-h" in names:
            continue
        if not help_text:
            return False
        required = not any(f"[{n}" in usage for n in names)
        if takes_value and not required and "default" not in help_text.lower():
            return False
    return True


def _help_cases() -> list[Case]:
    commands = [
        ("demo",), ("scene", "check"), ("scene", "show"), ("clicks",), ("calibrate",),
        ("site", "render"), ("site", "capture"), ("site", "info"), ("fit",), ("perceive",),
        ("console",),
    ]  # fmt: skip
    return [
        Case(f"{' '.join(c)} --help", (*c, "--help"), expect="ok", check=_help_names_defaults)
        for c in commands
    ]


def _attack_src() -> str:
    return os.environ.get("TELETWIN_ATTACK_SRC", str(ROOT / "src"))


def _to_closed_pipe(argv: tuple[str, ...], cwd: Path) -> Outcome:
    """Run ``teletwin ARGV`` with stdout a pipe whose reader has gone (``| head -1`` once it
    has its line): quiet (nothing on stderr) is right; a traceback is the defect."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    env = {**os.environ, "PYTHONPATH": _attack_src(), "MUJOCO_GL": "egl"}
    try:
        proc = subprocess.run([sys.executable, "-c", _CODE, *argv], cwd=cwd, env=env,
                              stdout=write_end, stderr=subprocess.PIPE, text=True,
                              errors="replace", timeout=120)  # fmt: skip
    except subprocess.TimeoutExpired:
        return "hang"
    finally:
        os.close(write_end)
    if "Traceback (most recent call last)" in proc.stderr:
        return "traceback"
    return "ok" if not proc.stderr.strip() else "silent_wrong"


def _pipe_cases(f: dict[str, Path], tmp: Path) -> list[Case]:
    commands = {
        "scene check | head -1": ("scene", "check", "smoke-lever"),
        "scene show | head -1": ("scene", "show", "smoke-lever"),
        "fit | head -1": ("fit", "sphere", str(f["cloud"])),
        "site info | head -1": ("site", "info", "space-ball"),
        "--help | head -1": ("--help",),
    }
    return [
        Case(name, call=lambda argv=argv: _to_closed_pipe(argv, tmp))
        for name, argv in commands.items()
    ]


def _info_counts_what_it_lists(proc: subprocess.CompletedProcess[str]) -> bool:
    text = proc.stdout
    head = re.search(r"(\d+) bodies, (\d+) joints", text)
    if head is None:
        return False
    bodies = re.search(r"^bodies.*:\n((?:  .*\n)*)", text, re.M)
    joints = re.search(r"^joints \(\d+\):\n((?:  .*\n)*)", text, re.M)
    listed_joints = len(joints[1].splitlines()) if joints else -1
    listed_bodies = len(bodies[1].splitlines()) if bodies else -1
    return (listed_bodies, listed_joints) == (int(head[1]), int(head[2]))


def _newcomer_cases(tmp: Path) -> list[Case]:
    frame, cloud = tmp / "out" / "frame.npz", tmp / "out" / "ball.pcd"
    capture = ("site", "capture", "space-ball", "-o", str(frame), "--cloud", str(cloud))
    return [
        Case("site info counts what it lists", ("site", "info", "space-ball"), expect="ok",
             check=_info_counts_what_it_lists),
        Case("site capture writes a frame and a cloud", (*capture, "--hue", "340", "20"),
             expect="ok", check=lambda p: frame.is_file() and cloud.is_file()),
        Case("perceive reads the captured frame", ("perceive", str(frame)), expect="ok",
             check=lambda p: "radius 3" in p.stdout),
        Case("fit sphere reads the captured cloud", ("fit", "sphere", str(cloud)), expect="ok",
             check=lambda p: "radius  0.03" in p.stdout),
        Case("site capture --hue 400 20", (*capture, "--hue", "400", "20"),
             check=_names("--hue")),
        Case("site capture of a world without a depth sensor",
             ("site", "capture", "smoke-lever", "-o", str(frame)), check=_names("rgbd")),
    ]  # fmt: skip


def cases(tmp: Path) -> list[Case]:
    f = _files(tmp)
    return [
        *_seed_cases(f, tmp),
        *_output_cases(f, tmp),
        *_help_cases(),
        *_pipe_cases(f, tmp),
        *_newcomer_cases(tmp),
    ]
