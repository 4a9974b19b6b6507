"""PCD files (PCL's format): ``DATA ascii``, ``binary`` and ``binary_compressed``.

The header is checked against the body: ``POINTS`` must equal ``WIDTH × HEIGHT`` and the
body must hold exactly that many records (less than one record of slack, a trailing newline,
is tolerated). ``binary_compressed`` is two uint32 (compressed and uncompressed size) and an
LZF stream (:mod:`~teletwin.perception.lzf`) of the fields one after another (field-major).
Fields named ``_`` are PCL's padding.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from teletwin.perception.cloud_file import (
    SCALAR_FIELDS,
    CloudFile,
    FloatArray,
    as_declared,
    err,
    header_count,
    normals_of,
    numbered_rows,
    parse_ascii,
    split_header,
    take_columns,
)
from teletwin.perception.lzf import LzfError, lzf_decompress

__all__ = ["read_pcd"]

_PCD_TYPES = {("F", 4): "<f4", ("F", 8): "<f8", ("U", 1): "<u1", ("U", 2): "<u2",
              ("U", 4): "<u4", ("I", 1): "<i1", ("I", 2): "<i2", ("I", 4): "<i4",
              ("U", 8): "<u8", ("I", 8): "<i8"}  # fmt: skip
_MAX_COUNT = 1 << 16  # PCL's widest descriptors (SHOT: 352 + 9) are far below


def read_pcd(path: Path, data: bytes) -> CloudFile:
    """The contents of a PCD file (its bytes, ``path`` for messages).

    Raises:
        CloudFileError: any fault of header or body, naming ``file:line`` and what is valid.
    """
    lines, body = split_header(path, data, b"DATA")
    head: dict[str, tuple[int, list[str]]] = {}
    for i, line in enumerate(lines, start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        key, *vals = s.split()
        head[key.upper()] = (i, vals)
    for key in ("FIELDS", "SIZE", "TYPE", "POINTS", "DATA"):
        if key not in head:
            raise err(path, len(lines), f"PCD header has no {key} line")
    f_ln, fields = head["FIELDS"]
    n_f = len(fields)
    counts = head.get("COUNT", (0, ["1"] * n_f))
    for key, (ln, vals) in (("SIZE", head["SIZE"]), ("TYPE", head["TYPE"]), ("COUNT", counts)):
        if len(vals) != n_f:
            raise err(path, ln, f"{key} has {len(vals)} entries, FIELDS has {n_f}")
    for axis in "xyz":
        if axis not in fields:
            raise err(path, f_ln, f"FIELDS {fields} has no {axis!r}")
    # PCL names padding fields "_" (several may appear); any other repeated name is an error.
    names = [f"_pad{i}" if name == "_" else name for i, name in enumerate(fields)]
    dup = sorted({a for a in names if names.count(a) > 1})
    if dup:
        raise err(path, f_ln, f"FIELDS names {dup} more than once; each field needs its own name")
    dtype_fields = []
    t_ln = head["TYPE"][0]
    for name, size, typ, count in zip(names, head["SIZE"][1], head["TYPE"][1], counts[1],
                                      strict=True):  # fmt: skip
        c = header_count(path, counts[0] or t_ln, f"COUNT of field {name!r}", count)
        key = (typ.upper(), header_count(path, head["SIZE"][0], f"SIZE of field {name!r}", size))
        if key not in _PCD_TYPES or not 1 <= c <= _MAX_COUNT:
            raise err(
                path,
                t_ln,
                f"field {name!r}: unsupported TYPE {typ} SIZE {size} COUNT {count}; valid: TYPE "
                f"F with SIZE 4 or 8, TYPE I or U with SIZE 1, 2, 4 or 8, COUNT 1–{_MAX_COUNT}",
            )
        if c != 1 and name in SCALAR_FIELDS:
            raise err(path, counts[0] or t_ln, f"field {name!r} must have COUNT 1, got {c}")
        dtype_fields.append((name, _PCD_TYPES[key], (c,)) if c > 1 else (name, _PCD_TYPES[key]))
    dt = np.dtype(dtype_fields)
    p_ln, vals = head["POINTS"]
    n = header_count(path, p_ln, "POINTS", vals[0] if len(vals) == 1 else " ".join(vals))
    w_ln, w_vals = head.get("WIDTH", (p_ln, [str(n)]))
    h_ln, h_vals = head.get("HEIGHT", (p_ln, ["1"]))
    width = header_count(path, w_ln, "WIDTH", " ".join(w_vals))
    height = header_count(path, h_ln, "HEIGHT", " ".join(h_vals))
    if width * height != n:
        raise err(
            path, p_ln, f"POINTS {n} is not WIDTH × HEIGHT = {width} × {height}; they must agree"
        )
    vp_ln, vp = head.get("VIEWPOINT", (0, ["0", "0", "0", "1", "0", "0", "0"]))
    try:
        viewpoint = np.array([float(v) for v in vp])
    except ValueError as exc:
        raise err(path, vp_ln, f"VIEWPOINT must be 7 numbers, got {' '.join(vp)!r}") from exc
    if viewpoint.shape != (7,) or not np.all(np.isfinite(viewpoint)):
        raise err(
            path, vp_ln, f"VIEWPOINT must be 7 finite numbers (tx ty tz qw qx qy qz), got {vp}"
        )
    d_ln, mode = head["DATA"]
    kind = (mode or [""])[0].lower()
    if kind == "ascii":
        n_vals = sum(int(c) for c in counts[1])
        rows = numbered_rows(data[body:], len(lines) + 1)
        if len(rows) != n:
            raise err(path, d_ln, f"POINTS says {n} but the body has {len(rows)} rows")
        flat = parse_ascii(path, rows, n_vals)
        offsets = np.cumsum([0] + [int(c) for c in counts[1]])
        col = {a: offsets[names.index(a)] for a in names}

        def take(axes: tuple[str, ...]) -> FloatArray:
            cols = [as_declared(flat[:, col[a]], dt[a].base) for a in axes]
            return np.column_stack(cols).reshape(-1, 3)

    elif kind in ("binary", "binary_compressed"):
        need = n * dt.itemsize
        if kind == "binary":
            have = len(data) - body
            # Less than one record of slack is tolerated (a trailing newline); more is a header
            # that under-counts its body.
            if have < need or have - need >= max(dt.itemsize, 1):
                extra = f" (room for {have // dt.itemsize})" if dt.itemsize else ""
                raise err(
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
            return take_columns(rec, axes)

    else:
        raise err(path, d_ln, f"DATA {kind!r} is not supported; valid: ascii, binary, "
                   "binary_compressed")  # fmt: skip
    pts = take(("x", "y", "z"))
    normals = normals_of(names, take)
    return CloudFile(pts, viewpoint[:3], viewpoint[3:], width, height, normals)


def _decompress_pcd(
    path: Path, line: int, data: bytes, body: int, n: int, dt: np.dtype
) -> np.ndarray:
    """Records (n,) of ``dt`` from a ``binary_compressed`` body (LZF, fields one after another).

    PCL writes two uint32 (compressed size, uncompressed size) and the LZF stream (possibly
    followed by padding); the uncompressed bytes hold each field's values for all points in
    turn (field-major).
    """
    if len(data) - body < 8:
        raise err(path, line, "binary_compressed body has no size header (8 bytes)")
    c_size, u_size = struct.unpack_from("<II", data, body)
    need = n * dt.itemsize
    if u_size != need:
        raise err(
            path,
            line,
            f"binary_compressed body says {u_size} bytes uncompressed, POINTS {n} × "
            f"{dt.itemsize}-byte points need {need}",
        )
    stream = memoryview(data)[body + 8 :]
    # Bytes after the stream are padding: PCL's own test captures carry ~4 kB of it (older
    # writers sized the file before compressing), and PCL's reader ignores it, as here.
    if c_size > len(stream):
        raise err(
            path,
            line,
            f"binary_compressed body says {c_size} compressed bytes, the file has {len(stream)}",
        )
    try:
        raw = lzf_decompress(stream[:c_size], u_size) if need else b""
    except LzfError as exc:
        raise err(path, line, f"binary_compressed body is corrupt: {exc}") from exc
    rec = np.empty(n, dtype=dt)
    pos = 0
    for name in dt.names or ():
        sub = dt[name]
        size = n * sub.itemsize
        count = n * (sub.itemsize // sub.base.itemsize)
        rec[name] = np.frombuffer(raw, sub.base, count, pos).reshape(rec[name].shape)
        pos += size
    return rec
