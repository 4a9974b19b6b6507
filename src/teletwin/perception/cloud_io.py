"""Read and write point-cloud files: PCD (ascii, binary, binary_compressed), PLY (ascii, binary
little-endian), XYZ text and NPY, so that captures from real sensors can be fitted.

Every malformed header or body raises :class:`~teletwin.errors.CloudFileError` naming the file
and the line (``scan.pcd:4: SIZE has 2 entries, FIELDS has 3``) and what would be valid. A
header that disagrees with its body (``POINTS 10`` over 3,000 points, ``WIDTH × HEIGHT`` ≠
``POINTS``) is an error, not a guess. Points come back as (N, 3) float64 metres, with the
normals (``normal_x normal_y normal_z`` in PCD, ``nx ny nz`` or ``normal_x …`` in PLY) when the
file has them. PCD's ``VIEWPOINT`` (sensor pose in the cloud's frame, ``tx ty tz qw qx qy qz``)
is kept, since the fit needs the sensor origin for its rays. Rows with NaN are kept as read
(organised PCD files mark missing pixels that way); callers decide what to do with them.

The formats live in :mod:`~teletwin.perception.pcd` and :mod:`~teletwin.perception.ply`;
this module picks one by extension, reads XYZ and NPY, and writes.

Why our own readers rather than ``pypcd4`` or ``plyfile``: both read well-formed files
correctly (pypcd4 all three PCD encodings), but neither checks a header against its body —
pypcd4 returns 10 points of a binary file saying ``POINTS 10`` over 3,000, plyfile 10
vertices of ``element vertex 10`` over 300 — and their faults are bare exceptions
(``element vertex -1``: "negative dimensions are not allowed") that name no file or line.
pypcd4 also pulls in pydantic (0.13 s of start-up for ``teletwin fit``) and a C LZF binding,
and XYZ, NPY and every message would still be ours. What PCL's format needs beyond numpy is
LZF (:mod:`teletwin.perception.lzf`, 40 lines).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from teletwin.errors import CloudFileError
from teletwin.perception.cloud_file import CloudFile, err
from teletwin.perception.pcd import read_pcd
from teletwin.perception.ply import read_ply

__all__ = ["CloudFile", "read_cloud", "write_cloud"]

Format = Literal["pcd", "ply", "xyz", "npy"]


def _format_of(path: Path, fmt: Format | None) -> Format:
    if fmt is not None:
        return fmt
    ext = path.suffix.lower()
    table: dict[str, Format] = {".pcd": "pcd", ".ply": "ply", ".xyz": "xyz", ".txt": "xyz",
                                ".npy": "npy"}  # fmt: skip
    if ext not in table:
        raise err(path, None, f"unknown cloud format {ext!r}; valid: .pcd .ply .xyz .txt .npy")
    return table[ext]


def _read_xyz(path: Path, data: bytes) -> CloudFile:
    rows = []
    for i, line in enumerate(data.decode("utf-8", errors="replace").splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.replace(",", " ").split()
        if len(tok) < 3:
            raise err(path, i, f"need at least 3 numbers x y z, got {len(tok)}")
        try:
            rows.append([float(t) for t in tok[:3]])
        except ValueError as exc:
            raise err(path, i, f"not numbers: {s[:60]!r}") from exc
    pts = np.array(rows, dtype=np.float64).reshape(-1, 3)
    return CloudFile(pts, width=len(pts))


def _unreadable(path: Path, exc: OSError) -> CloudFileError:
    """A file that cannot be opened: named by the path as given (its folder may be the
    mistake), not by its name alone as the errors inside a file are."""
    return CloudFileError(f"{path}: cannot read: {exc.strerror or exc}")


def _read_npy(path: Path) -> CloudFile:
    try:
        a = np.load(path, allow_pickle=False, mmap_mode=None)
    except (ValueError, EOFError, OSError) as exc:
        if isinstance(exc, OSError) and not path.is_file():
            raise _unreadable(path, exc) from exc
        raise err(
            path, None, f"not a .npy array file ({exc}); valid: np.save of an (N, 3) array"
        ) from exc
    if not isinstance(a, np.ndarray):
        a.close()
        raise err(path, None, "is an .npz archive, not a .npy array; valid: np.save of an "
                   "(N, 3) numeric array")  # fmt: skip
    if (
        a.ndim != 2
        or a.shape[1] < 3
        or not np.issubdtype(a.dtype, np.number)
        or np.issubdtype(a.dtype, np.complexfloating)
    ):
        raise err(path, None, f"NPY array must be real numbers of shape (N, ≥3), got "
                   f"{a.dtype} {a.shape}")  # fmt: skip
    return CloudFile(np.asarray(a[:, :3], dtype=np.float64), width=len(a))


def read_cloud(path: str | Path, *, fmt: Format | None = None) -> CloudFile:
    """Read a cloud file; the format comes from the extension unless given.

    Raises:
        CloudFileError: the file is missing, or malformed (message names file and line).
    """
    p = Path(path)
    kind = _format_of(p, fmt)
    if kind == "npy":
        return _read_npy(p)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise _unreadable(p, exc) from exc
    if not data:
        raise err(p, None, f"is empty (0 bytes); valid: a {kind.upper()} file")
    if kind == "pcd":
        return read_pcd(p, data)
    if kind == "ply":
        return read_ply(p, data)
    return _read_xyz(p, data)


def write_cloud(
    path: str | Path,
    points: npt.ArrayLike,
    *,
    fmt: Format | None = None,
    binary: bool = True,
    viewpoint_m: npt.ArrayLike = (0.0, 0.0, 0.0),
    viewpoint_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
    normals: npt.ArrayLike | None = None,
) -> Path:
    """Write (N, 3) points (float32 in PCD/PLY, float64 in XYZ/NPY).

    Args:
        path: destination; its extension picks the format unless ``fmt`` is given.
        points: (N, 3) metres.
        fmt: ``"pcd"``, ``"ply"``, ``"xyz"`` or ``"npy"``.
        binary: binary body for PCD (``DATA binary``) and PLY (little-endian); else ascii.
        viewpoint_m, viewpoint_wxyz: sensor pose for the PCD VIEWPOINT line.
        normals: optional (N, 3) normals, written as ``normal_x normal_y normal_z`` (PCD) or
            ``nx ny nz`` (PLY); not stored in XYZ/NPY.

    Raises:
        CloudFileError: points are not (N, 3), or the file cannot be written.
    """
    p = Path(path)
    kind = _format_of(p, fmt)
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise err(p, None, f"points must be (N, 3), got shape {pts.shape}")
    cols = pts
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float64)
        if nrm.shape != pts.shape:
            raise err(p, None, f"normals must be {pts.shape} like the points, got {nrm.shape}")
        if kind in ("pcd", "ply"):
            cols = np.hstack([pts, nrm])
    n, k = len(pts), cols.shape[1]
    try:
        if kind == "npy":
            np.save(p, pts)
            return p
        if kind == "xyz":
            np.savetxt(p, pts, fmt="%.9g")
            return p
        f32 = np.ascontiguousarray(cols, dtype="<f4")
        if kind == "pcd":
            vp = [*np.asarray(viewpoint_m, float).tolist(), *np.asarray(viewpoint_wxyz, float)]
            names = "x y z" + (" normal_x normal_y normal_z" if k == 6 else "")
            head = (
                f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {names}\n"
                f"SIZE {' '.join(['4'] * k)}\nTYPE {' '.join(['F'] * k)}\n"
                f"COUNT {' '.join(['1'] * k)}\nWIDTH {n}\nHEIGHT 1\n"
                f"VIEWPOINT {' '.join(f'{v:.9g}' for v in vp)}\nPOINTS {n}\n"
                f"DATA {'binary' if binary else 'ascii'}\n"
            )
        else:
            props = "".join(f"property float {a}\n" for a in ("x", "y", "z", "nx", "ny", "nz")[:k])
            head = (
                f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\n"
                f"element vertex {n}\n{props}end_header\n"
            )
        with p.open("wb") as fh:
            fh.write(head.encode("ascii"))
            if binary:
                fh.write(f32.tobytes())
            else:
                np.savetxt(fh, f32, fmt="%.9g")
    except OSError as exc:
        raise err(p, None, f"cannot write: {exc.strerror or exc}") from exc
    return p
