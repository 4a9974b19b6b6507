"""What the cloud-file readers share: :class:`CloudFile`, errors that name ``file:line``,
header lines, counts, ascii rows and record columns (:mod:`~teletwin.perception.pcd`,
:mod:`~teletwin.perception.ply`, :mod:`~teletwin.perception.cloud_io`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from teletwin.errors import CloudFileError

__all__ = [
    "MAX_HEADER_LINES",
    "NORMAL_NAMES",
    "SCALAR_FIELDS",
    "CloudFile",
    "FloatArray",
    "as_declared",
    "err",
    "header_count",
    "normals_of",
    "numbered_rows",
    "parse_ascii",
    "split_header",
    "take_columns",
]

FloatArray = npt.NDArray[np.float64]

NORMAL_NAMES = (("normal_x", "normal_y", "normal_z"), ("nx", "ny", "nz"))
MAX_HEADER_LINES = 200
SCALAR_FIELDS = ("x", "y", "z", "normal_x", "normal_y", "normal_z", "nx", "ny", "nz")


@dataclass(frozen=True, eq=False)
class CloudFile:
    """Contents of a cloud file.

    Attributes:
        points: (N, 3) float64, metres (NaN rows kept as read).
        viewpoint_m: (3,) sensor origin in the cloud's frame (PCD VIEWPOINT; else zeros).
        viewpoint_wxyz: (4,) sensor orientation quaternion (PCD VIEWPOINT; else identity).
        width, height: organisation (height 1 for an unorganised cloud).
        normals: (N, 3) float64 surface normals as stored in the file, or None.
    """

    points: FloatArray
    viewpoint_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    viewpoint_wxyz: FloatArray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    width: int = 0
    height: int = 1
    normals: FloatArray | None = None


def err(path: Path, line: int | None, msg: str) -> CloudFileError:
    where = f"{path.name}:{line}" if line is not None else path.name
    return CloudFileError(f"{where}: {msg}")


def split_header(path: Path, data: bytes, end_keyword: bytes) -> tuple[list[str], int]:
    """Header lines (decoded) up to and including the one starting with end_keyword."""
    lines: list[str] = []
    pos = 0
    while True:
        nl = data.find(b"\n", pos)
        if nl < 0:
            nl = len(data)  # a header may end with the file (an empty cloud, no newline)
            if pos >= nl:
                raise err(path, len(lines) + 1, f"header has no {end_keyword.decode()} line")
        raw = data[pos:nl].rstrip(b"\r")
        try:
            lines.append(raw.decode("ascii"))
        except UnicodeDecodeError as exc:
            raise err(path, len(lines) + 1, "header line is not ASCII text") from exc
        pos = nl + 1
        if raw.split(b" ", 1)[0].strip() == end_keyword:
            return lines, min(pos, len(data))
        if len(lines) > MAX_HEADER_LINES:
            raise err(
                path,
                len(lines),
                f"no {end_keyword.decode()} line in the first {MAX_HEADER_LINES} lines",
            )


def header_count(path: Path, line: int, what: str, text: str) -> int:
    """A non-negative integer header value, or a CloudFileError saying so."""
    try:
        v = int(text)
    except ValueError:
        v = -1
    if v < 0 or not text.strip().isdigit():
        raise err(path, line, f"{what} must be a non-negative integer, got {text!r}")
    return v


def numbered_rows(body: bytes, first_line: int) -> list[tuple[int, str]]:
    """Non-blank text rows of a body with their line numbers in the file."""
    rows = body.decode("ascii", errors="replace").split("\n")
    return [(first_line + i, r) for i, r in enumerate(rows) if r.strip()]


def parse_ascii(path: Path, rows: list[tuple[int, str]], width: int) -> FloatArray:
    """(rows, width) float64 from whitespace-separated text; the bad line named on failure."""
    if not rows:
        return np.zeros((0, width))
    try:
        flat = np.array([r.split() for _, r in rows], dtype=np.float64)
        if flat.ndim == 2 and flat.shape[1] == width:
            return flat
    except ValueError:
        pass
    for ln, r in rows:
        tok = r.split()
        if len(tok) != width:
            raise err(path, ln, f"row has {len(tok)} values, the header declares {width}")
        for t in tok:
            try:
                float(t)
            except ValueError:
                raise err(path, ln, f"{t[:20]!r} is not a number") from None
    raise err(path, rows[0][0], f"rows must have {width} numbers")


def take_columns(rec: np.ndarray, names: tuple[str, ...]) -> FloatArray:
    # Signalling-NaN bit patterns raise numpy's "invalid value in cast" as float64: muted (a
    # second stderr line); they come out as NaN, which the callers count and drop.
    with np.errstate(invalid="ignore"):
        return np.column_stack([rec[a].astype(np.float64) for a in names]).reshape(-1, 3)


def as_declared(values: FloatArray, dtype: np.dtype) -> FloatArray:
    """ascii values through the declared type (float32 for TYPE F SIZE 4), as PCL reads them.

    An integer field holding NaN or an out-of-range number casts to whatever the C cast gives
    (as in PCL); numpy's warning about it would be a second line on stderr, so it is muted.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        return values.astype(dtype).astype(np.float64)


def normals_of(
    names: list[str], take: Callable[[tuple[str, ...]], FloatArray]
) -> FloatArray | None:
    for triple in NORMAL_NAMES:
        if all(a in names for a in triple):
            return take(triple)
    return None
