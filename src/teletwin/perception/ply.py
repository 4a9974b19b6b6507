"""PLY files: ``ascii`` and ``binary_little_endian``, the vertex element (first) only."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from teletwin.perception.cloud_file import (
    CloudFile,
    FloatArray,
    err,
    header_count,
    normals_of,
    numbered_rows,
    parse_ascii,
    split_header,
    take_columns,
)

__all__ = ["read_ply"]

_PLY_TYPES = {"char": "i1", "uchar": "u1", "short": "i2", "ushort": "u2", "int": "i4",
              "uint": "u4", "float": "f4", "double": "f8", "int8": "i1", "uint8": "u1",
              "int16": "i2", "uint16": "u2", "int32": "i4", "uint32": "u4", "float32": "f4",
              "float64": "f8"}  # fmt: skip


def read_ply(path: Path, data: bytes) -> CloudFile:
    """The contents of a PLY file (its bytes, ``path`` for messages).

    Raises:
        CloudFileError: any fault of header or body, naming ``file:line`` and what is valid.
    """
    if data.split(b"\n", 1)[0].strip() != b"ply":
        raise err(path, 1, "a PLY file must start with 'ply'")
    lines, body = split_header(path, data, b"end_header")
    fmt, n, props, in_vertex = None, None, [], False
    for i, line in enumerate(lines[1:-1], start=2):
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            if len(tok) < 2 or tok[1] not in ("ascii", "binary_little_endian"):
                raise err(path, i, f"format {' '.join(tok[1:])!r} not supported; valid: ascii, "
                           "binary_little_endian")  # fmt: skip
            fmt = tok[1]
        elif tok[0] == "element":
            in_vertex = len(tok) == 3 and tok[1] == "vertex"
            if in_vertex:
                n = header_count(path, i, "the vertex count", tok[2])
            elif n is None:
                raise err(path, i, "the vertex element must come first")
        elif tok[0] == "property" and in_vertex:
            if len(tok) != 3 or tok[1] not in _PLY_TYPES:
                raise err(path, i, f"unsupported vertex property {' '.join(tok[1:])!r}; valid: "
                           f"'TYPE NAME' with TYPE one of {sorted(_PLY_TYPES)}")  # fmt: skip
            props.append((tok[2], "<" + _PLY_TYPES[tok[1]]))
        elif tok[0] != "property":
            raise err(path, i, f"unknown header keyword {tok[0]!r}")
    if fmt is None or n is None:
        raise err(path, len(lines), "header needs a format line and an 'element vertex N' line")
    names = [p[0] for p in props]
    dup = sorted({a for a in names if names.count(a) > 1})
    if dup:
        raise err(path, len(lines), f"vertex properties {dup} appear more than once")
    for axis in "xyz":
        if axis not in names:
            raise err(path, len(lines), f"vertex properties {names} have no {axis!r}")
    if fmt == "ascii":
        rows = numbered_rows(data[body:], len(lines) + 1)
        if len(rows) < n:
            raise err(path, len(lines), f"header says {n} vertices, body has {len(rows)} rows")
        flat = parse_ascii(path, rows[:n], len(props))

        def take(axes: tuple[str, ...]) -> FloatArray:
            return flat[:, [names.index(a) for a in axes]].reshape(-1, 3)

    else:
        dt = np.dtype(props)
        if len(data) - body < n * dt.itemsize:
            raise err(path, len(lines), f"binary body has {len(data) - body} bytes, {n} "
                       f"vertices of {dt.itemsize} bytes need {n * dt.itemsize}")  # fmt: skip
        rec = np.frombuffer(data, dtype=dt, count=n, offset=body)

        def take(axes: tuple[str, ...]) -> FloatArray:
            return take_columns(rec, axes)

    return CloudFile(take(("x", "y", "z")), width=n, normals=normals_of(names, take))
