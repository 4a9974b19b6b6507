"""Attacks on scene and world files (issue 10 §3, "Scene, world and correspondence files").

Each case writes one hostile (or, for ``expect="ok"``, one valid but unusual) scene or world
file and runs ``teletwin scene check``, ``scene show``, ``site info`` or ``site render`` on
it. A clean error names the file and the field or line; a case that must be refused and
exits 0 is silent-wrong (``fixed: 'false'`` read as bolted down, a typo'd camera key
ignored, a world whose error makes a size negative accepted).
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable
from pathlib import Path

from bench.hardening.harness import Case

__all__ = ["cases"]

CRATE = "objects:\n  crate: {kind: box, position: [1, 0, 0.5], size: [0.2, 0.3, 0.4]%s}\n"
BALL = "objects:\n  ball: {kind: sphere, position: [1, 0, 0.5], radius: 0.1%s}\n"
INTR = "{fx: 525, fy: 525, cx: 319.5, cy: 239.5, width: 640, height: 480}"
CAMERA = "cameras:\n  c: {intrinsics: %s, position: [0, 0, 1], look_at: [1, 0, 0.5]%s}\n"
# ~600 bytes: 8 levels of 9 aliases under a free-text field, 9⁸ ≈ 4.3e7 strings when *l7 is
# expanded (the old loader: 21 s, 1 GB, a 300 MB error message).
LAUGHS = (
    'description:\n  - &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
    + "".join(f"  - &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]\n" for i in range(1, 8))
)

Check = Callable[[subprocess.CompletedProcess[str]], bool]


def _err_names(*words: str) -> Check:
    """The last stderr line names every one of ``words``."""

    def check(proc: subprocess.CompletedProcess[str]) -> bool:
        lines = proc.stderr.strip().splitlines()
        return bool(lines) and all(w in lines[-1] for w in words) and len(lines[-1]) < 400

    return check


def _out_has(*words: str) -> Check:
    def check(proc: subprocess.CompletedProcess[str]) -> bool:
        return all(w in proc.stdout for w in words)

    return check


def _file(tmp: Path, name: str, body: str | bytes) -> str:
    path = tmp / name
    if isinstance(body, bytes):
        path.write_bytes(body)
    else:
        path.write_text(body)
    return str(path)


def _scene_cases(tmp: Path) -> list[Case]:
    bad: list[tuple[str, str | bytes, tuple[str, ...]]] = [
        ("non-UTF-8 byte", (CRATE % "").encode() + b"name: caf\xe9\n", ("UTF-8",)),
        ("color: 5", CRATE % ", color: 5", ("color",)),
        ("color: 'red'", CRATE % ", color: red", ("color",)),
        ("5000-digit integer", CRATE % (", mass_kg: " + "9" * 5000), ("line 2", "digits")),
        ("array nested 100,000 deep", "[" * 100_000 + "]" * 100_000, ("nested",)),
        ("mapping nested 10,000 deep", "{a: " * 10_000 + "1" + "}" * 10_000, ("nested",)),
        ("billion laughs", LAUGHS + "objects:\n  crate: {kind: box, size: *l7}\n", ("alias",)),
        ("cyclic alias", "objects: {crate: {kind: box, size: &a [1, 2, *a]}}\n", ()),
        (
            "duplicate object name",
            CRATE % "" + "  crate: {kind: sphere, radius: 0.1}\n",
            ("crate", "twice"),
        ),
        ("fixed: 'false' quoted", BALL % ", fixed: 'false'", ("fixed",)),
        ("fixed: 0", BALL % ", fixed: 0", ("fixed",)),
        ("fixed: 'no'", BALL % ", fixed: 'no'", ("fixed",)),
        ("mass_kg: '2.5' quoted", CRATE % ", mass_kg: '2.5'", ("mass_kg",)),
        ("size with a quoted number", CRATE.replace("0.3,", "'0.3',") % "", ("size",)),
        ("position with a boolean", CRATE.replace("[1, 0,", "[1, true,") % "", ("position",)),
        ("radius: .inf", BALL.replace("0.1", ".inf") % "", ("radius",)),
        ("kind: [box]", "objects:\n  crate: {kind: [box], size: [1, 1, 1]}\n", ("kind",)),
        (
            "face: [-x]",
            CRATE % "" + "  b: {kind: button, parent: crate, face: [-x], radius: "
            "0.01, length: 0.01}\n",
            ("face",),
        ),
        ("typo'd object key", CRATE % ", colour: [1, 0, 0]", ("colour", "valid")),
        (
            "typo'd camera key",
            CRATE % "" + CAMERA % (INTR, ", positon: [0, 0, 2]"),
            ("positon", "valid"),
        ),
        (
            "typo'd intrinsics key",
            CRATE % "" + CAMERA % (INTR.replace("fx", "fx: 1, f"), ""),
            ("intrinsics", "f"),
        ),
        ("width: 640.5", CRATE % "" + CAMERA % (INTR.replace("640", "640.5"), ""), ("width",)),
        ("width: '640'", CRATE % "" + CAMERA % (INTR.replace("640", "'640'"), ""), ("width",)),
        ("camera named 5", CRATE % "" + CAMERA.replace("  c:", "  5:") % (INTR, ""), ("cameras",)),
        ("robot forearm_m: '0.4'", CRATE % "" + "robot: {forearm_m: '0.4'}\n", ("forearm_m",)),
        ("robot base_yaw: true", CRATE % "" + "robot: {base_yaw: true}\n", ("base_yaw",)),
        ("robot typo'd key", CRATE % "" + "robot: {forearm: 0.4}\n", ("forearm", "valid")),
        ("name: 5", CRATE % "" + "name: 5\n", ("name",)),
        ("top-level typo", CRATE % "" + "camera: {}\n", ("camera", "valid")),
        ("sigma typo'd parameter", CRATE % ", sigma: {position.w: 0.1}", ("sigma",)),
        ("sigma: 'big'", CRATE % ", sigma: {yaw: big}", ("sigma.yaw",)),
        ("sigma 0", CRATE % ", sigma: {yaw: 0}", ("sigma.yaw",)),
        ("size on a sphere", BALL % ", size: [1, 1, 1]", ("size",)),
        ("rpy and rpy_deg", CRATE % ", rpy: [0, 0, 1], rpy_deg: [0, 0, 1]", ("rpy",)),
        (
            "lever joint_range reversed",
            "objects:\n  l: {kind: lever, size: [0.1, 0.1, 0.1], "
            "length: 0.2, radius: 0.01, joint_range: [1, 0]}\n",
            ("joint_range",),
        ),
        ("2 MB file", CRATE % "" + ("#" * 100 + "\n") * 20_000, ("larger",)),
        ("empty file", "", ("mapping",)),
        ("a list at top level", "- 1\n- 2\n", ("mapping",)),
        ("YAML syntax error", "objects: {crate: [1, 2\n", ("line",)),
        ("a timestamp as position", CRATE.replace("[1, 0, 0.5]", "2001-12-14") % "", ("position",)),
    ]
    out: list[Case] = []
    for i, (name, body, words) in enumerate(bad):
        path = _file(tmp, f"scene{i}.yaml", body)
        out.append(
            Case(f"scene check: {name}", ("scene", "check", path), check=_err_names(path, *words))
        )
    for name, body, words in bad[:4]:
        path = _file(tmp, f"show-{len(out)}.yaml", body)
        out.append(
            Case(f"scene show: {name}", ("scene", "show", path), check=_err_names(path, *words))
        )
    good = [
        ("built-in smoke-lever", "smoke-lever", ("is valid", "lever.position.x")),
        (
            "YAML 1.2 exponents 2e4, 5e-1",
            _file(tmp, "exp.yaml", CRATE % ", stiffness_n_per_m: 2e4, friction: 5e-1"),
            ("K 20000 N/m", "μ 0.5"),
        ),
        ("fixed: false unquoted", _file(tmp, "ball.yaml", BALL % ", fixed: false"), ("is valid",)),
        (
            "a small alias for shared intrinsics",
            _file(
                tmp,
                "alias.yaml",
                CRATE % ""
                + CAMERA % (f"&k {INTR}", "")
                + "  d: {intrinsics: *k, position: [0, 0.1, 1], look_at: [1, 0, 0.5]}\n",
            ),
            ("cameras: c, d",),
        ),
    ]
    for name, ref, words in good:
        out.append(
            Case(
                f"scene check: {name}", ("scene", "check", ref), expect="ok", check=_out_has(*words)
            )
        )
    return out


def _world_cases(tmp: Path) -> list[Case]:
    def world(errors: str, extra: str = "") -> str:
        return f"scene: smoke-lever\nerrors:\n{errors}{extra}"

    bad: list[tuple[str, str | bytes, tuple[str, ...]]] = [
        ("error makes lever.size.x < 0", world("  lever.size.x: -0.2\n"), ("lever.size.x", "> 0")),
        ("error makes lever.radius 0", world("  lever.radius: -0.012\n"), ("lever.radius", "> 0")),
        ("error makes fan.radius < 0", world("  fan.radius: -1.0\n"), ("fan.radius", "> 0")),
        ("error makes box.size.z < 0", world("  box.size.z: -0.6\n"), ("box.size.z", "> 0")),
        ("error quoted '0.1'", world("  lever.yaw: '0.1'\n"), ("lever.yaw",)),
        ("error true", world("  lever.yaw: true\n"), ("lever.yaw",)),
        ("error .inf", world("  lever.position.x: .inf\n"), ("lever.position.x",)),
        ("error on an unknown parameter", world("  lever.yawn: 0.1\n"), ("lever.yawn",)),
        ("duplicate error key", world("  lever.yaw: 0.1\n  lever.yaw: 0.2\n"), ("twice",)),
        ("typo'd top-level key", "scene: smoke-lever\nerorrs: {lever.yaw: 0.1}\n", ("erorrs",)),
        ("scene: 5", "scene: 5\n", ("scene",)),
        ("non-UTF-8 byte", world("  lever.yaw: 0.1\n").encode() + b"# \xff\n", ("UTF-8",)),
        ("billion laughs", LAUGHS + "scene: smoke-lever\nerrors: {lever.yaw: *l7}\n", ("alias",)),
    ]
    out: list[Case] = []
    for i, (name, body, words) in enumerate(bad):
        path = _file(tmp, f"world{i}.yaml", body)
        out.append(
            Case(f"site info: {name}", ("site", "info", path), check=_err_names(path, *words))
        )
    for name, body, words in bad[:2]:
        path = _file(tmp, f"render-{len(out)}.yaml", body)
        png = str(tmp / f"r{len(out)}.png")
        out.append(
            Case(
                f"site render: {name}",
                ("site", "render", path, "-o", png),
                check=_err_names(path, *words),
            )
        )
    good = world("  lever.size.x: 0.01\n")
    out.append(
        Case(
            "site info: a world that grows the lever base 1 cm",
            ("site", "info", _file(tmp, "good-world.yaml", good)),
            expect="ok",
            check=_out_has("site 'smoke-lever'"),
        )
    )
    return out


def cases(tmp: Path) -> list[Case]:
    return _scene_cases(tmp) + _world_cases(tmp)
