"""Read and write point-cloud files: PCD (ascii, binary), PLY (ascii, binary little-endian),
XYZ text and NPY, so that captures from real sensors can be fitted.

Every malformed header or body raises :class:`~teletwin.errors.CloudFileError` naming the file
and the line (``scan.pcd:4: SIZE has 2 entries, FIELDS has 3``). Points come back as (N, 3)
float64 metres; PCD's ``VIEWPOINT`` (sensor pose in the cloud's frame, ``tx ty tz qw qx qy qz``)
is kept, since the fit needs the sensor origin for its rays. Rows with NaN are kept as read
(organised PCD files mark missing pixels that way); callers decide what to do with them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from teletwin.errors import CloudFileError

__all__ = ["CloudFile", "read_cloud", "write_cloud"]

FloatArray = npt.NDArray[np.float64]
Format = Literal["pcd", "ply", "xyz", "npy"]

_PCD_TYPES = {("F", 4): "<f4", ("F", 8): "<f8", ("U", 1): "<u1", ("U", 2): "<u2",
              ("U", 4): "<u4", ("I", 1): "<i1", ("I", 2): "<i2", ("I", 4): "<i4",
              ("U", 8): "<u8", ("I", 8): "<i8"}  # fmt: skip
_PLY_TYPES = {"char": "i1", "uchar": "u1", "short": "i2", "ushort": "u2", "int": "i4",
              "uint": "u4", "float": "f4", "double": "f8", "int8": "i1", "uint8": "u1",
              "int16": "i2", "uint16": "u2", "int32": "i4", "uint32": "u4", "float32": "f4",
              "float64": "f8"}  # fmt: skip


@dataclass(frozen=True, eq=False)
class CloudFile:
    """Contents of a cloud file.

    Attributes:
        points: (N, 3) float64, metres (NaN rows kept as read).
        viewpoint_m: (3,) sensor origin in the cloud's frame (PCD VIEWPOINT; else zeros).
        viewpoint_wxyz: (4,) sensor orientation quaternion (PCD VIEWPOINT; else identity).
        width, height: organisation (height 1 for an unorganised cloud).
    """

    points: FloatArray
    viewpoint_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    viewpoint_wxyz: FloatArray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    width: int = 0
    height: int = 1


def _err(path: Path, line: int | None, msg: str) -> CloudFileError:
    where = f"{path.name}:{line}" if line is not None else path.name
    return CloudFileError(f"{where}: {msg}")


def _format_of(path: Path, fmt: Format | None) -> Format:
    if fmt is not None:
        return fmt
    ext = path.suffix.lower()
    table: dict[str, Format] = {".pcd": "pcd", ".ply": "ply", ".xyz": "xyz", ".txt": "xyz",
                                ".npy": "npy"}  # fmt: skip
    if ext not in table:
        raise _err(path, None, f"unknown cloud format {ext!r}; valid: .pcd .ply .xyz .txt .npy")
    return table[ext]


def _split_header(path: Path, data: bytes, end_keyword: bytes) -> tuple[list[str], int]:
    """Header lines (decoded) up to and including the one starting with end_keyword."""
    lines: list[str] = []
    pos = 0
    while True:
        nl = data.find(b"\n", pos)
        if nl < 0:
            raise _err(path, len(lines) + 1, f"header has no {end_keyword.decode()} line")
        raw = data[pos:nl].rstrip(b"\r")
        try:
            lines.append(raw.decode("ascii"))
        except UnicodeDecodeError as exc:
            raise _err(path, len(lines) + 1, "header line is not ASCII text") from exc
        pos = nl + 1
        if raw.split(b" ", 1)[0].strip() == end_keyword:
            return lines, pos
        if len(lines) > 200:
            raise _err(path, len(lines), f"no {end_keyword.decode()} line in the first 200 lines")


def _read_pcd(path: Path, data: bytes) -> CloudFile:
    lines, body = _split_header(path, data, b"DATA")
    head: dict[str, tuple[int, list[str]]] = {}
    for i, line in enumerate(lines, start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        key, *vals = s.split()
        head[key.upper()] = (i, vals)
    for key in ("FIELDS", "SIZE", "TYPE", "POINTS", "DATA"):
        if key not in head:
            raise _err(path, len(lines), f"PCD header has no {key} line")
    fields = head["FIELDS"][1]
    n_f = len(fields)
    counts = head.get("COUNT", (0, ["1"] * n_f))
    for key, (ln, vals) in (("SIZE", head["SIZE"]), ("TYPE", head["TYPE"]), ("COUNT", counts)):
        if len(vals) != n_f:
            raise _err(path, ln, f"{key} has {len(vals)} entries, FIELDS has {n_f}")
    for axis in "xyz":
        if axis not in fields:
            raise _err(path, head["FIELDS"][0], f"FIELDS {fields} has no {axis!r}")
    dtype_fields = []
    for name, size, typ, count, ln in zip(
        fields, head["SIZE"][1], head["TYPE"][1], counts[1], [head["TYPE"][0]] * n_f, strict=True
    ):
        try:
            key = (typ.upper(), int(size))
            c = int(count)
        except ValueError as exc:
            raise _err(path, ln, f"field {name!r}: bad SIZE {size!r} or COUNT {count!r}") from exc
        if key not in _PCD_TYPES or c < 1:
            raise _err(path, ln, f"field {name!r}: unsupported TYPE {typ} SIZE {size} COUNT {c}")
        dtype_fields.append((name, _PCD_TYPES[key], (c,)) if c > 1 else (name, _PCD_TYPES[key]))
    dt = np.dtype(dtype_fields)
    ln, vals = head["POINTS"]
    try:
        n = int(vals[0])
    except (IndexError, ValueError) as exc:
        raise _err(path, ln, f"POINTS must be a count, got {' '.join(vals)!r}") from exc
    width = int(head.get("WIDTH", (0, [str(n)]))[1][0])
    height = int(head.get("HEIGHT", (0, ["1"]))[1][0])
    vp_ln, vp = head.get("VIEWPOINT", (0, ["0", "0", "0", "1", "0", "0", "0"]))
    try:
        viewpoint = np.array([float(v) for v in vp])
    except ValueError as exc:
        raise _err(path, vp_ln, f"VIEWPOINT must be 7 numbers, got {' '.join(vp)!r}") from exc
    if viewpoint.shape != (7,):
        raise _err(path, vp_ln, f"VIEWPOINT must be 7 numbers (tx ty tz qw qx qy qz), got {vp}")
    d_ln, mode = head["DATA"]
    kind = (mode or [""])[0].lower()
    if kind == "ascii":
        rows = data[body:].decode("ascii", errors="replace").split("\n")
        rows = [r for r in rows if r.strip()]
        if len(rows) != n:
            raise _err(path, d_ln, f"POINTS says {n} but the body has {len(rows)} rows")
        width_vals = sum(int(c) for c in counts[1])
        try:
            flat = np.array([r.split() for r in rows], dtype=np.float64)
        except ValueError as exc:
            bad = next(i for i, r in enumerate(rows) if len(r.split()) != width_vals)
            raise _err(
                path, len(lines) + 1 + bad, f"row has {len(rows[bad].split())} values"
            ) from exc
        flat = flat.reshape(len(rows), -1) if len(rows) else np.zeros((0, width_vals))
        if flat.shape[1] != width_vals:
            raise _err(path, len(lines) + 1, f"rows must have {width_vals} values")
        offsets = np.cumsum([0] + [int(c) for c in counts[1]])
        # Values are of the declared type (float32 for TYPE F SIZE 4), as PCL reads them.
        pts = np.column_stack(
            [flat[:, offsets[fields.index(a)]].astype(dt[a].base).astype(np.float64) for a in "xyz"]
        ).reshape(-1, 3)
    elif kind == "binary":
        need = n * dt.itemsize
        if len(data) - body < need:
            raise _err(
                path, d_ln, f"binary body has {len(data) - body} bytes, {n} points need {need}"
            )
        rec = np.frombuffer(data, dtype=dt, count=n, offset=body)
        pts = np.column_stack([rec[a].astype(np.float64) for a in "xyz"]).reshape(-1, 3)
    else:
        raise _err(path, d_ln, f"DATA {kind!r} is not supported; valid: ascii, binary")
    return CloudFile(pts, viewpoint[:3], viewpoint[3:], width, height)


def _read_ply(path: Path, data: bytes) -> CloudFile:
    if data.split(b"\n", 1)[0].strip() != b"ply":
        raise _err(path, 1, "a PLY file must start with 'ply'")
    lines, body = _split_header(path, data, b"end_header")
    if not lines or lines[0].strip() != "ply":
        raise _err(path, 1, "a PLY file must start with 'ply'")
    fmt, n, props, in_vertex = None, None, [], False
    for i, line in enumerate(lines[1:-1], start=2):
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            if len(tok) < 2 or tok[1] not in ("ascii", "binary_little_endian"):
                raise _err(path, i, f"format {' '.join(tok[1:])!r} not supported; valid: ascii, "
                           "binary_little_endian")  # fmt: skip
            fmt = tok[1]
        elif tok[0] == "element":
            in_vertex = len(tok) == 3 and tok[1] == "vertex"
            if in_vertex:
                try:
                    n = int(tok[2])
                except ValueError as exc:
                    raise _err(path, i, f"vertex count must be an integer, got {tok[2]!r}") from exc
            elif n is None:
                raise _err(path, i, "the vertex element must come first")
        elif tok[0] == "property" and in_vertex:
            if len(tok) != 3 or tok[1] not in _PLY_TYPES:
                raise _err(path, i, f"unsupported vertex property {' '.join(tok[1:])!r}")
            props.append((tok[2], "<" + _PLY_TYPES[tok[1]]))
        elif tok[0] != "property":
            raise _err(path, i, f"unknown header keyword {tok[0]!r}")
    if fmt is None or n is None:
        raise _err(path, len(lines), "header needs a format line and an 'element vertex N' line")
    names = [p[0] for p in props]
    for axis in "xyz":
        if axis not in names:
            raise _err(path, len(lines), f"vertex properties {names} have no {axis!r}")
    if fmt == "ascii":
        rows = [r for r in data[body:].decode("ascii", errors="replace").split("\n") if r.strip()]
        if len(rows) < n:
            raise _err(path, len(lines), f"header says {n} vertices, body has {len(rows)} rows")
        try:
            flat = np.array([r.split()[: len(props)] for r in rows[:n]], dtype=np.float64)
        except ValueError as exc:
            raise _err(path, len(lines) + 1, "vertex rows must be numbers") from exc
        if flat.ndim != 2 or flat.shape[1] != len(props):
            raise _err(path, len(lines) + 1, f"vertex rows must have {len(props)} values")
        pts = flat[:, [names.index(a) for a in "xyz"]]
    else:
        dt = np.dtype(props)
        if len(data) - body < n * dt.itemsize:
            raise _err(path, len(lines), f"binary body too short for {n} vertices")
        rec = np.frombuffer(data, dtype=dt, count=n, offset=body)
        pts = np.column_stack([rec[a].astype(np.float64) for a in "xyz"])
    return CloudFile(pts, width=n)


def _read_xyz(path: Path, data: bytes) -> CloudFile:
    rows = []
    for i, line in enumerate(data.decode("utf-8", errors="replace").splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.replace(",", " ").split()
        if len(tok) < 3:
            raise _err(path, i, f"need at least 3 numbers x y z, got {len(tok)}")
        try:
            rows.append([float(t) for t in tok[:3]])
        except ValueError as exc:
            raise _err(path, i, f"not numbers: {s[:60]!r}") from exc
    pts = np.array(rows, dtype=np.float64).reshape(-1, 3)
    return CloudFile(pts, width=len(pts))


def read_cloud(path: str | Path, *, fmt: Format | None = None) -> CloudFile:
    """Read a cloud file; the format comes from the extension unless given.

    Raises:
        CloudFileError: the file is missing, or malformed (message names file and line).
    """
    p = Path(path)
    kind = _format_of(p, fmt)
    try:
        if kind == "npy":
            try:
                a = np.load(p, allow_pickle=False)
            except ValueError as exc:
                raise _err(p, None, f"not a plain numeric .npy array: {exc}") from exc
            if a.ndim != 2 or a.shape[1] < 3 or not np.issubdtype(a.dtype, np.number):
                raise _err(p, None, f"NPY array must be numeric (N, ≥3), got {a.dtype} {a.shape}")
            return CloudFile(np.asarray(a[:, :3], dtype=np.float64), width=len(a))
        data = p.read_bytes()
    except OSError as exc:
        raise _err(p, None, f"cannot read: {exc.strerror or exc}") from exc
    if kind == "pcd":
        return _read_pcd(p, data)
    if kind == "ply":
        return _read_ply(p, data)
    return _read_xyz(p, data)


def write_cloud(
    path: str | Path,
    points: npt.ArrayLike,
    *,
    fmt: Format | None = None,
    binary: bool = True,
    viewpoint_m: npt.ArrayLike = (0.0, 0.0, 0.0),
    viewpoint_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
) -> Path:
    """Write (N, 3) points (float32 in PCD/PLY, float64 in XYZ/NPY).

    Args:
        path: destination; its extension picks the format unless ``fmt`` is given.
        points: (N, 3) metres.
        fmt: ``"pcd"``, ``"ply"``, ``"xyz"`` or ``"npy"``.
        binary: binary body for PCD (``DATA binary``) and PLY (little-endian); else ascii.
        viewpoint_m, viewpoint_wxyz: sensor pose for the PCD VIEWPOINT line.

    Raises:
        CloudFileError: points are not (N, 3), or the file cannot be written.
    """
    p = Path(path)
    kind = _format_of(p, fmt)
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise _err(p, None, f"points must be (N, 3), got shape {pts.shape}")
    n = len(pts)
    try:
        if kind == "npy":
            np.save(p, pts)
            return p
        if kind == "xyz":
            np.savetxt(p, pts, fmt="%.9g")
            return p
        f32 = np.ascontiguousarray(pts, dtype="<f4")
        if kind == "pcd":
            vp = [*np.asarray(viewpoint_m, float).tolist(), *np.asarray(viewpoint_wxyz, float)]
            head = (
                "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n"
                f"SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
                f"VIEWPOINT {' '.join(f'{v:.9g}' for v in vp)}\nPOINTS {n}\n"
                f"DATA {'binary' if binary else 'ascii'}\n"
            )
        else:
            head = (
                f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\n"
                f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
                "end_header\n"
            )
        with p.open("wb") as fh:
            fh.write(head.encode("ascii"))
            if binary:
                fh.write(f32.tobytes())
            else:
                np.savetxt(fh, f32, fmt="%.9g")
    except OSError as exc:
        raise _err(p, None, f"cannot write: {exc.strerror or exc}") from exc
    return p
