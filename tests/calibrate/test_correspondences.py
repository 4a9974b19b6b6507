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
