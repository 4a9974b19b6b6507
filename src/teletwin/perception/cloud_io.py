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

Why our own reader rather than ``pypcd4`` or ``plyfile``: both read what they are given
correctly, but neither checks a header against its body (pypcd4 returns 10 points of a file
saying ``POINTS 10`` over 3,000; a bad header is a bare ``ValueError``), pypcd4 pulls in
pydantic (0.13 s of start-up for ``teletwin fit``) and a C LZF binding, and together they would
still leave XYZ, NPY and every error message to us. What PCL's format needs beyond numpy is
LZF (:mod:`teletwin.perception.lzf`, 40 lines).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from teletwin.errors import CloudFileError
from teletwin.perception.lzf import LzfError, lzf_decompress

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
_NORMAL_NAMES = (("normal_x", "normal_y", "normal_z"), ("nx", "ny", "nz"))
_MAX_HEADER_LINES = 200
_MAX_COUNT = 1 << 16  # PCL's widest descriptors (SHOT: 352 + 9) are far below
_SCALAR_FIELDS = ("x", "y", "z", "normal_x", "normal_y", "normal_z", "nx", "ny", "nz")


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
            nl = len(data)  # a header may end with the file (an empty cloud, no newline)
            if pos >= nl:
                raise _err(path, len(lines) + 1, f"header has no {end_keyword.decode()} line")
        raw = data[pos:nl].rstrip(b"\r")
        try:
            lines.append(raw.decode("ascii"))
        except UnicodeDecodeError as exc:
            raise _err(path, len(lines) + 1, "header line is not ASCII text") from exc
        pos = nl + 1
        if raw.split(b" ", 1)[0].strip() == end_keyword:
            return lines, min(pos, len(data))
        if len(lines) > _MAX_HEADER_LINES:
            raise _err(
                path,
                len(lines),
                f"no {end_keyword.decode()} line in the first {_MAX_HEADER_LINES} lines",
            )


def _count(path: Path, line: int, what: str, text: str) -> int:
    """A non-negative integer header value, or a CloudFileError saying so."""
    try:
        v = int(text)
    except ValueError:
        v = -1
    if v < 0 or not text.strip().isdigit():
        raise _err(path, line, f"{what} must be a non-negative integer, got {text!r}")
    return v


def _numbered_rows(body: bytes, first_line: int) -> list[tuple[int, str]]:
    """Non-blank text rows of a body with their line numbers in the file."""
    rows = body.decode("ascii", errors="replace").split("\n")
    return [(first_line + i, r) for i, r in enumerate(rows) if r.strip()]


def _parse_ascii(path: Path, rows: list[tuple[int, str]], width: int) -> FloatArray:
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
            raise _err(path, ln, f"row has {len(tok)} values, the header declares {width}")
        for t in tok:
            try:
                float(t)
            except ValueError:
                raise _err(path, ln, f"{t[:20]!r} is not a number") from None
    raise _err(path, rows[0][0], f"rows must have {width} numbers")


def _take(rec: np.ndarray, names: tuple[str, ...]) -> FloatArray:
    # Signalling-NaN bit patterns raise numpy's "invalid value in cast" as float64: muted (a
    # second stderr line); they come out as NaN, which the callers count and drop.
    with np.errstate(invalid="ignore"):
        return np.column_stack([rec[a].astype(np.float64) for a in names]).reshape(-1, 3)


def _as_declared(values: FloatArray, dtype: np.dtype) -> FloatArray:
    """ascii values through the declared type (float32 for TYPE F SIZE 4), as PCL reads them.

    An integer field holding NaN or an out-of-range number casts to whatever the C cast gives
    (as in PCL); numpy's warning about it would be a second line on stderr, so it is muted.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        return values.astype(dtype).astype(np.float64)


def _normals_of(names: list[str], take) -> FloatArray | None:
    for triple in _NORMAL_NAMES:
        if all(a in names for a in triple):
            return take(triple)
    return None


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
    f_ln, fields = head["FIELDS"]
    n_f = len(fields)
    counts = head.get("COUNT", (0, ["1"] * n_f))
    for key, (ln, vals) in (("SIZE", head["SIZE"]), ("TYPE", head["TYPE"]), ("COUNT", counts)):
        if len(vals) != n_f:
            raise _err(path, ln, f"{key} has {len(vals)} entries, FIELDS has {n_f}")
    for axis in "xyz":
        if axis not in fields:
            raise _err(path, f_ln, f"FIELDS {fields} has no {axis!r}")
    # PCL names padding fields "_" (several may appear); any other repeated name is an error.
    names = [f"_pad{i}" if name == "_" else name for i, name in enumerate(fields)]
    dup = sorted({a for a in names if names.count(a) > 1})
    if dup:
        raise _err(path, f_ln, f"FIELDS names {dup} more than once; each field needs its own name")
    dtype_fields = []
    t_ln = head["TYPE"][0]
    for name, size, typ, count in zip(names, head["SIZE"][1], head["TYPE"][1], counts[1],
                                      strict=True):  # fmt: skip
        c = _count(path, counts[0] or t_ln, f"COUNT of field {name!r}", count)
        key = (typ.upper(), _count(path, head["SIZE"][0], f"SIZE of field {name!r}", size))
        if key not in _PCD_TYPES or not 1 <= c <= _MAX_COUNT:
            raise _err(
                path,
                t_ln,
                f"field {name!r}: unsupported TYPE {typ} SIZE {size} COUNT {count}; valid: TYPE "
                f"F with SIZE 4 or 8, TYPE I or U with SIZE 1, 2, 4 or 8, COUNT 1–{_MAX_COUNT}",
            )
        if c != 1 and name in _SCALAR_FIELDS:
            raise _err(path, counts[0] or t_ln, f"field {name!r} must have COUNT 1, got {c}")
        dtype_fields.append((name, _PCD_TYPES[key], (c,)) if c > 1 else (name, _PCD_TYPES[key]))
    dt = np.dtype(dtype_fields)
    p_ln, vals = head["POINTS"]
    n = _count(path, p_ln, "POINTS", vals[0] if len(vals) == 1 else " ".join(vals))
    w_ln, w_vals = head.get("WIDTH", (p_ln, [str(n)]))
    h_ln, h_vals = head.get("HEIGHT", (p_ln, ["1"]))
    width = _count(path, w_ln, "WIDTH", " ".join(w_vals))
    height = _count(path, h_ln, "HEIGHT", " ".join(h_vals))
    if width * height != n:
        raise _err(
            path, p_ln, f"POINTS {n} is not WIDTH × HEIGHT = {width} × {height}; they must agree"
        )
    vp_ln, vp = head.get("VIEWPOINT", (0, ["0", "0", "0", "1", "0", "0", "0"]))
    try:
        viewpoint = np.array([float(v) for v in vp])
    except ValueError as exc:
        raise _err(path, vp_ln, f"VIEWPOINT must be 7 numbers, got {' '.join(vp)!r}") from exc
    if viewpoint.shape != (7,) or not np.all(np.isfinite(viewpoint)):
        raise _err(
            path, vp_ln, f"VIEWPOINT must be 7 finite numbers (tx ty tz qw qx qy qz), got {vp}"
        )
    d_ln, mode = head["DATA"]
    kind = (mode or [""])[0].lower()
    if kind == "ascii":
        n_vals = sum(int(c) for c in counts[1])
        rows = _numbered_rows(data[body:], len(lines) + 1)
        if len(rows) != n:
            raise _err(path, d_ln, f"POINTS says {n} but the body has {len(rows)} rows")
        flat = _parse_ascii(path, rows, n_vals)
        offsets = np.cumsum([0] + [int(c) for c in counts[1]])
        col = {a: offsets[names.index(a)] for a in names}

        def take(axes: tuple[str, ...]) -> FloatArray:
            cols = [_as_declared(flat[:, col[a]], dt[a].base) for a in axes]
            return np.column_stack(cols).reshape(-1, 3)

    elif kind in ("binary", "binary_compressed"):
        need = n * dt.itemsize
        if kind == "binary":
            have = len(data) - body
            # Less than one record of slack is tolerated (a trailing newline); more is a header
            # that under-counts its body.
            if have < need or have - need >= max(dt.itemsize, 1):
                extra = f" (room for {have // dt.itemsize})" if dt.itemsize else ""
                raise _err(
                    path,
                    d_ln,
                    f"binary body has {have} bytes{extra}, POINTS {n} × {dt.itemsize}-byte "
                    f"points need {need}; POINTS, WIDTH and HEIGHT must describe the body",
                )
            raw = memoryview(data)[body : body + need]
            rec = np.frombuffer(raw, dtype=dt, count=n)
        else:
            rec = _decompress_pcd(path, d_ln, data, body, n, dt)

        def take(axes: tuple[str, ...]) -> FloatArray:
            return _take(rec, axes)

    else:
        raise _err(path, d_ln, f"DATA {kind!r} is not supported; valid: ascii, binary, "
                   "binary_compressed")  # fmt: skip
    pts = take(("x", "y", "z"))
    normals = _normals_of(names, take)
    return CloudFile(pts, viewpoint[:3], viewpoint[3:], width, height, normals)


def _decompress_pcd(
    path: Path, line: int, data: bytes, body: int, n: int, dt: np.dtype
) -> np.ndarray:
    """Records (n,) of ``dt`` from a ``binary_compressed`` body (LZF, fields one after another).

    PCL writes two uint32 (compressed size, uncompressed size) and the LZF stream; the
    uncompressed bytes hold each field's values for all points in turn (field-major).
    """
    if len(data) - body < 8:
        raise _err(path, line, "binary_compressed body has no size header (8 bytes)")
    c_size, u_size = struct.unpack_from("<II", data, body)
    need = n * dt.itemsize
    if u_size != need:
        raise _err(
            path,
            line,
            f"binary_compressed body says {u_size} bytes uncompressed, POINTS {n} × "
            f"{dt.itemsize}-byte points need {need}",
        )
    stream = memoryview(data)[body + 8 :]
    if c_size > len(stream) or len(stream) - c_size > 1:  # a trailing newline at most
        raise _err(
            path,
            line,
            f"binary_compressed body says {c_size} compressed bytes, the file has {len(stream)}",
        )
    try:
        raw = lzf_decompress(stream[:c_size], u_size) if need else b""
    except LzfError as exc:
        raise _err(path, line, f"binary_compressed body is corrupt: {exc}") from exc
    rec = np.empty(n, dtype=dt)
    pos = 0
    for name in dt.names or ():
        sub = dt[name]
        size = n * sub.itemsize
        count = n * (sub.itemsize // sub.base.itemsize)
        rec[name] = np.frombuffer(raw, sub.base, count, pos).reshape(rec[name].shape)
        pos += size
    return rec


def _read_ply(path: Path, data: bytes) -> CloudFile:
    if data.split(b"\n", 1)[0].strip() != b"ply":
        raise _err(path, 1, "a PLY file must start with 'ply'")
    lines, body = _split_header(path, data, b"end_header")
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
                n = _count(path, i, "the vertex count", tok[2])
            elif n is None:
                raise _err(path, i, "the vertex element must come first")
        elif tok[0] == "property" and in_vertex:
            if len(tok) != 3 or tok[1] not in _PLY_TYPES:
                raise _err(path, i, f"unsupported vertex property {' '.join(tok[1:])!r}; valid: "
                           f"'TYPE NAME' with TYPE one of {sorted(_PLY_TYPES)}")  # fmt: skip
            props.append((tok[2], "<" + _PLY_TYPES[tok[1]]))
        elif tok[0] != "property":
            raise _err(path, i, f"unknown header keyword {tok[0]!r}")
    if fmt is None or n is None:
        raise _err(path, len(lines), "header needs a format line and an 'element vertex N' line")
    names = [p[0] for p in props]
    dup = sorted({a for a in names if names.count(a) > 1})
    if dup:
        raise _err(path, len(lines), f"vertex properties {dup} appear more than once")
    for axis in "xyz":
        if axis not in names:
            raise _err(path, len(lines), f"vertex properties {names} have no {axis!r}")
    if fmt == "ascii":
        rows = _numbered_rows(data[body:], len(lines) + 1)
        if len(rows) < n:
            raise _err(path, len(lines), f"header says {n} vertices, body has {len(rows)} rows")
        flat = _parse_ascii(path, rows[:n], len(props))

        def take(axes: tuple[str, ...]) -> FloatArray:
            return flat[:, [names.index(a) for a in axes]].reshape(-1, 3)

    else:
        dt = np.dtype(props)
        if len(data) - body < n * dt.itemsize:
            raise _err(path, len(lines), f"binary body has {len(data) - body} bytes, {n} "
                       f"vertices of {dt.itemsize} bytes need {n * dt.itemsize}")  # fmt: skip
        rec = np.frombuffer(data, dtype=dt, count=n, offset=body)

        def take(axes: tuple[str, ...]) -> FloatArray:
            return _take(rec, axes)

    return CloudFile(take(("x", "y", "z")), width=n, normals=_normals_of(names, take))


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


def _read_npy(path: Path) -> CloudFile:
    try:
        a = np.load(path, allow_pickle=False, mmap_mode=None)
    except (ValueError, EOFError, OSError) as exc:
        if isinstance(exc, OSError) and not path.is_file():
            raise _err(path, None, f"cannot read: {exc.strerror or exc}") from exc
        raise _err(
            path, None, f"not a .npy array file ({exc}); valid: np.save of an (N, 3) array"
        ) from exc
    if not isinstance(a, np.ndarray):
        a.close()
        raise _err(path, None, "is an .npz archive, not a .npy array; valid: np.save of an "
                   "(N, 3) numeric array")  # fmt: skip
    if (
        a.ndim != 2
        or a.shape[1] < 3
        or not np.issubdtype(a.dtype, np.number)
        or np.issubdtype(a.dtype, np.complexfloating)
    ):
        raise _err(path, None, f"NPY array must be real numbers of shape (N, ≥3), got "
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
        raise _err(p, None, f"cannot read: {exc.strerror or exc}") from exc
    if not data:
        raise _err(p, None, f"is empty (0 bytes); valid: a {kind.upper()} file")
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
        raise _err(p, None, f"points must be (N, 3), got shape {pts.shape}")
    cols = pts
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float64)
        if nrm.shape != pts.shape:
            raise _err(p, None, f"normals must be {pts.shape} like the points, got {nrm.shape}")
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
        raise _err(p, None, f"cannot write: {exc.strerror or exc}") from exc
    return p
