"""argparse types: seeds, output files and folders, help that names defaults."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from teletwin.cli.argtypes import (
    SEED_HELP,
    SEED_MAX,
    ArgumentParser,
    bounded,
    output_dir,
    output_file,
    seed,
    smoke_beta,
)


@pytest.mark.parametrize("text", ["-5", "-1", "4294967296", "1.5", "x", "", "nan"])
def test_seed_refuses_what_numpy_cannot_seed_with_and_says_the_range(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match="whole number from 0 to 4294967295"):
        seed(text)


def test_seed_takes_the_whole_range() -> None:
    assert (seed("0"), seed("42"), seed(str(SEED_MAX))) == (0, 42, 2**32 - 1)


def test_bounded_prints_integer_bounds_as_integers() -> None:
    port = bounded(int, expected="a port number", name="port", low=0, high=65535)
    with pytest.raises(argparse.ArgumentTypeError, match="between 0 and 65535, got '70000'"):
        port("70000")


def test_output_file_creates_a_missing_folder(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "x.png"
    assert output_file(suffixes=(".png",))(str(target)) == target
    assert target.parent.is_dir() and not target.exists()


def test_output_file_refuses_a_folder_a_wrong_suffix_and_a_file_in_the_way(
    tmp_path: Path,
) -> None:
    png = output_file(suffixes=(".png", ".jpg"))
    with pytest.raises(argparse.ArgumentTypeError, match="is a folder; expected a file ending"):
        png(str(tmp_path))
    with pytest.raises(argparse.ArgumentTypeError, match=r"expected a file ending \.png or \.jpg"):
        png(str(tmp_path / "x.txt"))
    blocker = tmp_path / "f"
    blocker.write_text("")
    with pytest.raises(argparse.ArgumentTypeError, match="is a file, not a folder"):
        png(str(blocker / "x.png"))
    with pytest.raises(argparse.ArgumentTypeError, match="is empty"):
        png("")
    assert png(str(tmp_path / "UPPER.PNG")).name == "UPPER.PNG"  # extension case ignored


def test_output_dir_creates_folders_and_refuses_a_file(tmp_path: Path) -> None:
    assert output_dir(str(tmp_path / "new" / "run")).is_dir()
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(argparse.ArgumentTypeError, match="is a file; expected a folder"):
        output_dir(str(f))
    with pytest.raises(argparse.ArgumentTypeError, match="is a file, not a folder"):
        output_dir(str(f / "sub"))


def test_help_appends_defaults_once_and_leaves_flags_alone() -> None:
    p = ArgumentParser(prog="t", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threshold", type=float, default=0.005, help="inlier distance, m")
    p.add_argument("--said", default=3, help="already says it (default 3)")
    p.add_argument("--hue", nargs=2, type=float, default=(340.0, 20.0), help="hue range")
    p.add_argument("--seed", type=seed, default=0, help=SEED_HELP)
    p.add_argument("--json", action="store_true", help="print JSON")
    text = " ".join(p.format_help().split())
    assert "inlier distance, m (default 0.005)" in text
    assert text.count("(default 3)") == 1
    assert "hue range (default 340.0 20.0)" in text
    assert "4294967295 (default 0)" in text
    assert "print JSON" in text and "default False" not in text


@pytest.mark.parametrize("text", ["-1", "50.5", "nan", "inf", "thick"])
def test_smoke_beta_is_a_density_from_0_to_50_per_metre(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError):
        smoke_beta(text)
    assert (smoke_beta("0"), smoke_beta("5"), smoke_beta("50")) == (0.0, 5.0, 50.0)
