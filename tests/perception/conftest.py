"""Shared synthetic frames (rendering one costs ~0.3 s, so they are built once per session)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from teletwin.perception.synthetic import SyntheticFrame, render_ball_scene


@pytest.fixture(scope="session")
def frame() -> SyntheticFrame:
    """A red 35 mm ball at 0.8 m with Kinect v1 noise."""
    return render_ball_scene(np.random.default_rng(7), distance_m=0.8)


@pytest.fixture(scope="session")
def clean_frame() -> SyntheticFrame:
    """The same kind of scene without depth noise."""
    return render_ball_scene(np.random.default_rng(8), distance_m=0.7, noise=False)


def _lzf_compress(data: bytes) -> bytes:
    """An LZF compressor written for the tests, independent of the reader.

    It follows the format of PCL's ``pcl::lzfCompress`` (liblzf's ``lzf_c.c``): literal runs of
    1–32 bytes behind a control byte ``len − 1``; back-references of 3–264 bytes up to 8,192 bytes
    back as ``(len − 2) << 5 | off >> 8`` (with an extra length byte when ``len − 2 ≥ 7``) and
    ``off & 0xff``, ``off`` being the distance minus one. Greedy matching on 3-byte keys, with
    overlapping matches (runs), as liblzf makes them.
    """
    out = bytearray()
    literal = bytearray()
    last: dict[bytes, int] = {}
    i, n = 0, len(data)

    def flush() -> None:
        while literal:
            chunk = literal[:32]
            out.append(len(chunk) - 1)
            out.extend(chunk)
            del literal[:32]

    while i < n:
        ref = None
        if i + 3 <= n:
            key = data[i : i + 3]
            ref = last.get(key)
            last[key] = i
        if ref is not None and i - ref <= 8192:
            length, limit = 3, min(264, n - i)
            while length < limit and data[ref + length] == data[i + length]:
                length += 1
            flush()
            off = i - ref - 1
            code = length - 2
            if code < 7:
                out.append((code << 5) | (off >> 8))
            else:
                out.append((7 << 5) | (off >> 8))
                out.append(code - 7)
            out.append(off & 0xFF)
            i += length
        else:
            literal.append(data[i])
            i += 1
    flush()
    return bytes(out)


@pytest.fixture(scope="session")
def lzf_compress() -> Callable[[bytes], bytes]:
    """The tests' own LZF compressor (PCL's ``lzfCompress`` stream format)."""
    return _lzf_compress
