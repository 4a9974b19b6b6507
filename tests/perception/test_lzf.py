import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.perception.lzf import LzfError, lzf_decompress


def test_literal_and_overlapping_back_reference_by_hand() -> None:
    # "abc" as a literal run (ctrl 2), then 9 bytes from 3 back (overlapping: "abcabcabc"),
    # ctrl = (9 − 2) → 7 needs the extra length byte 0: 0b111_00000, 0, offset 3 − 1 = 2.
    stream = bytes([2, *b"abc", 0b1110_0000, 0, 2])
    assert lzf_decompress(stream, 12) == b"abcabcabcabc"


@given(data=st.binary(max_size=3000), period=st.integers(1, 12))
@settings(max_examples=60, deadline=None)
def test_round_trip_through_an_independent_encoder(lzf_compress, data: bytes, period: int) -> None:
    repeated = (data[:period] * 50) + data  # runs make overlapping back-references
    assert lzf_decompress(lzf_compress(repeated), len(repeated)) == repeated


@pytest.mark.parametrize(
    ("stream", "size", "message"),
    [
        (bytes([5, 1, 2]), 6, "literal run of 6 bytes at byte 0 passes the end"),
        (bytes([0, 7, 0b0010_0000]), 4, "back-reference at byte 2 is cut off"),
        (bytes([0, 7, 0b0010_0000, 9]), 4, "reaches 10 bytes back, before the start"),
        (bytes([1, 7, 7]), 1, "more than the 1 bytes declared"),
        (bytes([1, 7, 7]), 3, "decompresses to 2 bytes, 3 declared"),
    ],
)
def test_corrupt_streams_are_reported(stream: bytes, size: int, message: str) -> None:
    with pytest.raises(LzfError, match=message):
        lzf_decompress(stream, size)


def test_float_data_like_a_pcd_field(lzf_compress) -> None:
    z = np.repeat(np.float32([1.25, 1.5]), 500).tobytes()
    assert lzf_decompress(lzf_compress(z), len(z)) == z
