"""The import contract: layers import downwards only, and the console through public names.

Every module under ``src/teletwin`` is parsed with :mod:`ast` (nothing is imported). Each
``import`` and ``from … import`` of a teletwin module — at module level, in a function or
under ``TYPE_CHECKING`` alike — is checked against the layers of ``docs/design.md``:

    errors, pickling, clock → geometry → camera, link → scene → render, calibrate, perception
    → sim, master, report → missions → console → cli

A package may import its own modules, and any package of a lower layer; never one of a higher
layer, nor another package of its own layer — except ``errors``, the exception base every module
raises from, which is the floor beneath all layers (``clock`` and ``pickling`` use it too).
Every package must in addition use other packages only through the names their ``__init__``
lists in ``__all__`` (``from teletwin.scene import tcp_pose``, never
``from teletwin.scene.tcp import …``), and the console — the part a remote site would talk
to — nothing of the simulator at all: what it needs of the site comes over the link or from
the mission registry.
"""

from __future__ import annotations

import ast
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "teletwin"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "pickling", "clock"),
    ("geometry",),
    ("camera", "link"),
    ("scene",),
    ("render", "calibrate", "perception"),
    ("sim", "master", "report", "record"),
    ("missions",),
    ("console",),
    ("cli",),
)

# Importable from every layer, its own included.
FLOOR: tuple[str, ...] = ("errors",)
# Packages not yet held to "other packages only through their ``__init__``'s ``__all__``";
# the list shrinks to nothing (a package leaves it once its imports are public).
NOT_YET_PUBLIC_ONLY: tuple[str, ...] = ()
# Packages held to it: every other one.
PUBLIC_ONLY: tuple[str, ...] = tuple(
    pkg for layer in LAYERS for pkg in layer if pkg not in NOT_YET_PUBLIC_ONLY
)
# Lower packages a package must not import even though the layers would allow it.
NEVER: dict[str, tuple[str, ...]] = {"console": ("sim",)}


@dataclass(frozen=True)
class Violation:
    """One import that breaks the contract: where it is and why."""

    path: str
    line: int
    imported: str
    why: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: imports {self.imported}: {self.why}"


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _absolute(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    """The absolute module a ``from … import`` reads from (relative imports resolved)."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _exports(root: Path, package: str) -> frozenset[str] | None:
    """Names in ``__all__`` of ``root/<package>/__init__.py`` (or ``root/<package>.py``)."""
    path = root / package / "__init__.py"
    if not path.exists():
        path = root / f"{package}.py"
    if not path.exists():
        return None
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        targets = node.targets if isinstance(node, ast.Assign) else []
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            value = ast.literal_eval(node.value)  # type: ignore[union-attr]
            return frozenset(value)
    return frozenset()


def check_imports(
    root: Path,
    layers: Sequence[Sequence[str]] = LAYERS,
    *,
    floor: Sequence[str] = FLOOR,
    public_only: Sequence[str] = PUBLIC_ONLY,
    never: dict[str, tuple[str, ...]] = NEVER,
) -> list[Violation]:
    """Every import under ``root`` (a package directory) that breaks the contract.

    Args:
        root: the top package's directory (its name is the import prefix).
        layers: package names per layer, bottom first.
        floor: packages every package may import, its own layer's included.
        public_only: packages that may use others only through their ``__all__``.
        never: package → lower packages it must not import all the same.
    """
    top = root.name
    level = {pkg: k for k, names in enumerate(layers) for pkg in names}
    exports: dict[str, frozenset[str] | None] = {}
    out: list[Violation] = []
    unplaced: set[str] = set()
    for path in sorted(root.rglob("*.py")):
        module = _module_name(root, path)
        parts = module.split(".")
        if len(parts) < 2:
            continue  # the top package's own __init__
        here = parts[1]
        rel = str(path.relative_to(root.parent))
        if here not in level:
            if here not in unplaced:
                unplaced.add(here)
                out.append(Violation(rel, 1, module, f"package {here!r} is in no layer"))
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [(a.name, None) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                src = _absolute(node, module, path.name == "__init__.py")
                targets = [(src, [a.name for a in node.names])]
            else:
                continue
            for target, names in targets:
                tparts = target.split(".")
                if tparts[0] != top or len(tparts) < 2:
                    continue  # a third-party module, or the top package itself
                there = tparts[1]
                if there == here:
                    continue
                if there in never.get(here, ()):
                    why = f"{here} must not import {there} at all"
                elif there in floor:
                    why = ""
                elif there not in level:
                    why = f"package {there!r} is in no layer"
                elif level[there] > level[here]:
                    why = f"{here} (layer {level[here]}) must not import {there} ({level[there]})"
                elif level[there] == level[here]:
                    why = f"{here} and {there} are on one layer and must not import each other"
                else:
                    why = ""
                if not why and here in public_only:
                    if there not in exports:
                        exports[there] = _exports(root, there)
                    public = exports[there] or frozenset()
                    if len(tparts) > 2:
                        why = f"{here} must import {top}.{there}, not its module {target}"
                    elif names is not None:
                        private = sorted(n for n in names if n not in public)
                        if private:
                            why = f"{private} not in {top}.{there}.__all__"
                if why:
                    out.append(Violation(rel, node.lineno, target, why))
    return out


def test_teletwin_keeps_its_layers():
    found = check_imports(SRC)
    assert not found, "import contract broken:\n" + "\n".join(map(str, found))


def test_each_package_not_yet_public_only_still_needs_to_be():
    # A package whose imports have become public leaves NOT_YET_PUBLIC_ONLY, so that a new
    # private import there fails test_teletwin_keeps_its_layers.
    clean = []
    for pkg in NOT_YET_PUBLIC_ONLY:
        found = check_imports(SRC, public_only=(pkg,))
        if not any(v.path.startswith(f"{SRC.name}/{pkg}/") for v in found):
            clean.append(pkg)
    assert clean == [], f"remove {clean} from NOT_YET_PUBLIC_ONLY: their imports are all public"


def test_every_package_is_in_a_layer():
    packages = {p.name for p in SRC.iterdir() if (p / "__init__.py").exists()}
    modules = {p.stem for p in SRC.glob("*.py") if p.stem != "__init__"}
    assert packages | modules == {pkg for layer in LAYERS for pkg in layer}


# ----------------------------------------------------------------- the checker itself
def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "pkg"
    for name, text in files.items():
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for d in [root, *[p for p in root.rglob("*") if p.is_dir()]]:
        (d / "__init__.py").touch()
    return root


_SMALL = (("base",), ("mid_a", "mid_b"), ("ui",))


def test_the_checker_passes_a_clean_tree(tmp_path):
    root = _tree(
        tmp_path,
        {
            "base/__init__.py": "__all__ = ['Thing']\nfrom pkg.base.core import Thing\n",
            "base/core.py": "Thing = 1\n",
            "mid_a/x.py": "from pkg.base import Thing\nfrom . import y\nfrom .y import z\n",
            "mid_a/y.py": "import numpy\nz = 1\n",
            "ui/app.py": "import pkg.base\nfrom pkg.base import Thing\n",
        },
    )
    assert check_imports(root, _SMALL, floor=(), public_only=("ui",), never={}) == []


def test_the_floor_and_the_never_list(tmp_path):
    files = {
        "base/__init__.py": "__all__ = ['Thing']\nThing = 1\n",
        "errs/__init__.py": "__all__ = ['Oops']\nOops = 1\n",
        "base/core.py": "from pkg.errs import Oops\n",  # the floor, from its own layer
        "ui/app.py": "from pkg.errs import Oops\nfrom pkg.mid_a import x\n",
    }
    root = _tree(tmp_path, files)
    layers = (("base", "errs"), ("mid_a",), ("ui",))
    assert check_imports(root, layers, floor=("errs",), public_only=(), never={}) == []
    found = check_imports(root, layers, floor=("errs",), public_only=(), never={"ui": ("mid_a",)})
    assert [(v.path, v.line) for v in found] == [("pkg/ui/app.py", 2)]
    assert "must not import mid_a at all" in found[0].why


@pytest.mark.parametrize(
    ("files", "line", "why"),
    [
        # a lower layer importing a higher one, inside a function
        ({"base/core.py": "def f():\n    from pkg.ui import app\n"}, 2, "must not import ui"),
        # two packages of one layer
        ({"mid_a/x.py": "import pkg.mid_b.y\n"}, 1, "one layer"),
        # a relative import that climbs into a higher package
        ({"mid_a/x.py": "\nfrom ..ui import app\n"}, 2, "must not import ui"),
        # under TYPE_CHECKING counts too
        (
            {
                "base/core.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                "    import pkg.mid_a\n"
            },
            3,
            "must not import mid_a",
        ),
        # the console-like package reaching into a module, or a name not in __all__
        ({"ui/app.py": "from pkg.base.core import Thing\n"}, 1, "not its module"),
        ({"ui/app.py": "from pkg.base import Hidden\n"}, 1, "not in pkg.base.__all__"),
        # a package nobody placed
        ({"extra/m.py": "x = 1\n"}, 1, "in no layer"),
    ],
)
def test_the_checker_finds_a_planted_violation(tmp_path, files, line, why):
    root = _tree(tmp_path, {"base/__init__.py": "__all__ = ['Thing']\nThing = 1\n", **files})
    found = check_imports(root, _SMALL, floor=(), public_only=("ui",), never={})
    assert len(found) == 1, found
    assert found[0].line == line and why in found[0].why
