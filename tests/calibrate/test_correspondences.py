"""The correspondences JSON: round trip and validation messages."""

from pathlib import Path

import pytest

from teletwin.calibrate import (
    Correspondence,
    Correspondences,
    load_correspondences,
    parse_correspondences,
    save_correspondences,
)
from teletwin.errors import CalibrationError


def test_round_trip(tmp_path: Path) -> None:
    c = Correspondences(
        (Correspondence("left", "lever.handle_tip", (312.25, 140.5), 0.5),),
        ("lever.position.x",),
    )
    save_correspondences(c, tmp_path / "c.json")
    assert load_correspondences(tmp_path / "c.json") == c


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"pts": []}, "expected an object with a 'points' list"),
        ({"points": [{"camera": "left", "pixel": [1, 2]}]}, r"points\[0\]: missing \['feature'\]"),
        (
            {"points": [{"camera": "left", "feature": "a.b", "pixel": [1]}]},
            r"pixel must be \[u, v\]",
        ),
        (
            {"points": [{"camera": "left", "feature": "a.b", "pixel": [1, 2], "sigma_px": 0}]},
            "sigma_px must be > 0",
        ),
        ({"points": [], "estimate": "lever.yaw"}, "'estimate' must be a list"),
    ],
)
def test_validation(data: dict, match: str) -> None:
    with pytest.raises(CalibrationError, match=match):
        parse_correspondences(data, source="c.json")


def test_nan_pixel_names_the_point(tmp_path: Path) -> None:
    p = tmp_path / "c.json"
    p.write_text(
        '{"points": [{"camera": "left", "feature": "lever.handle_tip", "pixel": [NaN, 3]}]}'
    )
    with pytest.raises(
        CalibrationError, match=r"points\[0\] \(left lever.handle_tip\): pixel is not finite"
    ):
        load_correspondences(p)
    p.write_text("{not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        load_correspondences(p)


POINT = '{"camera": "left", "feature": "lever.handle_tip", "pixel": [3, 4]%s}'


@pytest.mark.parametrize(
    ("body", "match"),
    [
        # The typo used to be ignored, and the point weighted with the default 1 px.
        (
            '{"points": [%s]}' % (POINT % ', "sigma": 0.5'),
            r"c.json: points\[0\]: unknown field\(s\) \['sigma'\]; "
            r"valid: \['camera', 'feature', 'pixel', 'sigma_px'\]",
        ),
        (
            '{"points": [], "estimates": ["lever.yaw"]}',
            r"c.json: top level: unknown field\(s\) \['estimates'\]; valid: \['description', "
            r"'estimate', 'points'\]",
        ),
        ('{"points": [%s]}' % (POINT % ', "sigma_px": Infinity'), r"sigma_px must be > 0 and "),
        ('{"points": [%s]}' % (POINT % ', "sigma_px": "0.5"'), r"sigma_px must be > 0 and "),
        (
            '{"points": [%s]}' % (POINT % "").replace("3, 4", "9" * 5000 + ", 4"),  # noqa: UP031
            r"an integer of "
            r"5000 digits \(at most 30\)",
        ),
        ('{"points": %s}' % ("[" * 100_000 + "]" * 100_000), r"nested deeper than 32 levels"),
        ('{"points": %s}' % ("[" * 40 + "]" * 40), r"nested deeper than 32 levels"),
        ('{"points": [%s' % (POINT % ""), r"not valid JSON: line 1 column \d+: Expecting"),
    ],
)
def test_bad_files_get_one_short_line(tmp_path: Path, body: str, match: str) -> None:
    p = tmp_path / "c.json"
    p.write_text(body)
    with pytest.raises(CalibrationError, match=match) as info:
        load_correspondences(p)
    assert "\n" not in str(info.value) and len(str(info.value)) < 300


def test_non_utf8_bytes_are_named(tmp_path: Path) -> None:
    p = tmp_path / "c.json"
    p.write_bytes(b'\xff\xfe{"points": []}')
    with pytest.raises(CalibrationError, match=r"c.json: not UTF-8 text \(byte 0xff at offset 0\)"):
        load_correspondences(p)
