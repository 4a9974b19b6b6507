"""argparse value types and help formatting shared by every ``teletwin`` command.

A ``type=`` here turns bad input into argparse's one-line ``argument --x: …`` error that says
what would be valid, before any work starts. Output paths follow one rule: a missing folder
on the way to ``-o FILE`` or ``--out DIR`` is created; a path that is a file where a folder is
needed (or the reverse), or a file name with an extension the command cannot write, is refused.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

__all__ = [
    "SEED_HELP",
    "SEED_MAX",
    "SMOKE_BETA_MAX_PER_M",
    "ArgumentParser",
    "DefaultsHelpFormatter",
    "bounded",
    "output_dir",
    "output_file",
    "seed",
    "smoke_beta",
]

T = TypeVar("T", int, float)

SEED_MAX = 2**32 - 1
SEED_HELP = "random seed, a whole number from 0 to 4294967295 (default %(default)s)"


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else f"{v:g}"


def bounded(
    cast: Callable[[str], T],
    *,
    expected: str,
    name: str = "",
    low: float = -math.inf,
    high: float = math.inf,
    unit: str = "",
) -> Callable[[str], T]:
    """A ``type=`` for argparse: ``cast(text)``, finite and in [``low``, ``high``].

    Args:
        cast: ``int`` or ``float``.
        expected: what a value is, for "expected …, got 'x'" (e.g. "seconds").
        name, unit: for "NAME must be between LOW and HIGH UNIT, got 'x'".
    """

    def parse(text: str) -> T:
        try:
            v = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(
                f"{name} must be between {_num(low)} and {_num(high)}{unit}, got {text!r}"
            )
        return v

    return parse


SMOKE_BETA_MAX_PER_M = 50.0  # far past "the camera shows nothing" (5/m over a metre or two)
smoke_beta = bounded(
    float,
    expected="a density per metre",
    name="smoke density",
    low=0.0,
    high=SMOKE_BETA_MAX_PER_M,
    unit=" per metre",
)
"""A ``type=`` for ``--smoke``: the smoke's extinction β, 1/m, in [0, 50]."""


def seed(text: str) -> int:
    """A ``type=`` for ``--seed``: a whole number in [0, 2³²−1] (what NumPy's generators take).

    >>> seed("7")
    7
    """
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 0 <= v <= SEED_MAX:
        raise argparse.ArgumentTypeError(
            f"expected a whole number from 0 to {SEED_MAX}, got {text!r}"
        )
    return v


def _refuse_blocked_ancestors(path: Path, text: str) -> None:
    """Refuse a path with a file where one of its folders should be."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise argparse.ArgumentTypeError(
                    f"{text!r}: {str(parent)!r} is a file, not a folder"
                )
            return


def _make_folder(folder: Path, text: str) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise argparse.ArgumentTypeError(
            f"{text!r}: cannot create folder {str(folder)!r} ({exc.strerror or exc})"
        ) from None


def output_file(*, suffixes: Sequence[str]) -> Callable[[str], Path]:
    """A ``type=`` for ``-o FILE``: a file name ending in one of ``suffixes``; its folder is
    created if missing.

    Args:
        suffixes: accepted extensions, lower case with the dot (``(".png",)``).
    """
    valid = suffixes[0] if len(suffixes) == 1 else f"{', '.join(suffixes[:-1])} or {suffixes[-1]}"

    def parse(text: str) -> Path:
        path = Path(text)
        if not text or path.is_dir():
            what = "is a folder" if text else "is empty"
            raise argparse.ArgumentTypeError(f"{text!r} {what}; expected a file ending {valid}")
        if path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a file ending {valid}")
        _refuse_blocked_ancestors(path, text)
        _make_folder(path.parent, text)
        return path

    return parse


def output_dir(text: str) -> Path:
    """A ``type=`` for ``--out DIR``: a folder, created (with its parents) if missing."""
    path = Path(text)
    if not text:
        raise argparse.ArgumentTypeError("expected a folder name, got ''")
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file; expected a folder")
    _refuse_blocked_ancestors(path, text)
    _make_folder(path, text)
    return path


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Appends "(default …)" to an option's help unless the help already names its default.

    Flags (``store_true``), required options and options without a default (``None``) are left
    as written: for those the help itself says what happens when the option is absent.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            "default" in text.lower()
            or not action.option_strings
            or action.required
            or default is None
            or default is argparse.SUPPRESS
            or isinstance(default, bool)
            or default == ""
        ):
            return text
        if isinstance(default, (list, tuple)):
            shown = " ".join(str(v) for v in default)
        else:
            shown = str(default)
        return f"{text} (default {shown.replace('%', '%%')})"


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose help appends defaults (:class:`DefaultsHelpFormatter`),
    whatever ``formatter_class`` a command asks for; its sub-parsers are of this class too."""

    def __init__(
        self,
        *args,
        formatter_class: type[argparse.HelpFormatter] = argparse.HelpFormatter,
        **kwargs,
    ) -> None:
        if not issubclass(formatter_class, DefaultsHelpFormatter):
            formatter_class = type(
                f"Defaults{formatter_class.__name__}",
                (DefaultsHelpFormatter, formatter_class),
                {},
            )
        super().__init__(*args, formatter_class=formatter_class, **kwargs)
