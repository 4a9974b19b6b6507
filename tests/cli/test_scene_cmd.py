"""``teletwin scene check|show`` and the world-reading commands on hostile files: one line."""

from pathlib import Path

import pytest

from teletwin.cli.main import main


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("command", ["check", "show"])
def test_hostile_scene_files_are_one_line(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "s.yaml"
    path.write_bytes(b"objects:\n  crate: {kind: box, size: [1, 1, 1], color: 5}\n")
    assert main(["scene", command, str(path)]) == 2
    assert _one_error_line(capsys) == (
        f"teletwin: error: {path}: objects.crate.color: expected 3 or 4 numbers, got 5"
    )
    path.write_bytes(b"objects: {}\n# caf\xe9\n")
    assert main(["scene", command, str(path)]) == 2
    assert "not UTF-8 text (byte 0xe9 at offset 17)" in _one_error_line(capsys)


@pytest.mark.parametrize(
    "argv",
    [
        ["site", "info", "WORLD"],
        ["site", "render", "WORLD", "-o", "x.png"],
        ["clicks", "WORLD", "-o", "c.json"],
    ],
)
def test_a_world_whose_error_makes_a_size_negative_is_refused_by_every_command(
    argv: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    world = tmp_path / "w.yaml"
    world.write_text("scene: smoke-lever\nerrors:\n  lever.size.x: -0.2\n")
    assert main([str(world) if a == "WORLD" else a for a in argv]) == 2
    assert _one_error_line(capsys).endswith(
        "errors.lever.size.x: -0.2 m makes it -0.12 m (nominal 0.08 m); a size must stay > 0 m"
    )
