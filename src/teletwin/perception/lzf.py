"""LZF decompression, for PCL's ``DATA binary_compressed`` PCD bodies.

PCL compresses with its copy of liblzf (``pcl::lzfCompress``, ``lzf_c.c``); the stream is a
sequence of tokens, each starting with a control byte ``ctrl``:

- ``ctrl < 32``: a literal run — the next ``ctrl + 1`` bytes are copied as they are;
- otherwise a back-reference of length ``(ctrl >> 5) + 2`` (when ``ctrl >> 5 == 7`` one more
  byte is added to the length), to the output ``((ctrl & 0x1f) << 8) + next_byte + 1`` bytes
  back. The source may overlap the bytes being written (a run of one repeated pattern).

A hand-written decoder, not a dependency: it is the one piece of PCL's format not covered by
numpy, 40 lines, and its failures (a truncated or lying stream) must be reported against the
file, which a C extension's bare ``ValueError`` does not do.
"""

from __future__ import annotations

__all__ = ["LzfError", "lzf_decompress"]


class LzfError(ValueError):
    """The stream is malformed; the message says where (byte offset) and why."""


def lzf_decompress(data: bytes | memoryview, size: int) -> bytes:
    """Decompress an LZF stream whose decompressed length is known.

    Args:
        data: the compressed bytes.
        size: the decompressed length in bytes (PCD stores it beside the compressed length).

    Returns:
        Exactly ``size`` bytes.

    Raises:
        LzfError: a token runs past the input, a back-reference points before the start of the
            output, or the output is not ``size`` bytes long.
    """
    src = bytes(data)
    n_in = len(src)
    out = bytearray()
    ip = 0
    while ip < n_in:
        ctrl = src[ip]
        ip += 1
        if ctrl < 32:
            run = ctrl + 1
            if ip + run > n_in:
                raise LzfError(f"literal run of {run} bytes at byte {ip - 1} passes the end")
            out += src[ip : ip + run]
            ip += run
        else:
            length = ctrl >> 5
            if length == 7:
                if ip >= n_in:
                    raise LzfError(f"back-reference at byte {ip - 1} is cut off")
                length += src[ip]
                ip += 1
            if ip >= n_in:
                raise LzfError(f"back-reference at byte {ip - 1} is cut off")
            back = ((ctrl & 0x1F) << 8) + src[ip] + 1
            ip += 1
            length += 2
            start = len(out) - back
            if start < 0:
                raise LzfError(
                    f"back-reference at byte {ip - 2} reaches {back} bytes back, before the start"
                )
            if back >= length:
                out += out[start : start + length]
            else:  # overlapping copy: the last `back` bytes repeat
                period = out[start:]
                out += (period * (length // back + 1))[:length]
        if len(out) > size:
            raise LzfError(f"decompresses to more than the {size} bytes declared")
    if len(out) != size:
        raise LzfError(f"decompresses to {len(out)} bytes, {size} declared")
    return bytes(out)
