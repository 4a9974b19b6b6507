"""Worlds: the hidden errors of the real site, validated when the world is loaded."""

from pathlib import Path

import pytest

from teletwin.errors import SceneError
from teletwin.scene import load_scene, load_world


def _world(tmp_path: Path, errors: str) -> Path:
    path = tmp_path / "w.yaml"
    path.write_text(f"scene: smoke-lever\nerrors:\n{errors}")
    return path


def test_builtin_world_carries_the_papers_error() -> None:
    w = load_world("smoke-lever")
    # 4.5 cm along the line of sight and 1.0 cm across it, turned by 3° (Oyama §4.2).
    assert w.errors["lever.yaw"] == pytest.approx(0.05236)
    assert w.true_value("lever.position.x") == pytest.approx(0.66 + 0.04003)


@pytest.mark.parametrize(
    ("errors", "match"),
    [
        # The lever base is 0.08 m deep: −0.2 m of error leaves −0.12 m.
        (
            "  lever.size.x: -0.2\n",
            r"errors\.lever\.size\.x: -0\.2 m makes it -0\.12 m \(nominal "
            r"0\.08 m\); a size must stay > 0 m",
        ),
        ("  lever.radius: -0.012\n", r"errors\.lever\.radius: -0\.012 m makes it 0 m"),
        ("  fan.radius: -1\n", r"errors\.fan\.radius"),
    ],
)
def test_an_error_that_makes_a_size_not_positive_is_refused(
    tmp_path: Path, errors: str, match: str
) -> None:
    path = _world(tmp_path, errors)
    with pytest.raises(SceneError, match=match) as info:
        load_world(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("errors", "match"),
    [
        ("  lever.yaw: '0.1'\n", r"errors\.lever\.yaw \(m or rad\): expected a number, got '0.1'"),
        ("  lever.yaw: true\n", r"errors\.lever\.yaw \(m or rad\): expected a number, got True"),
        ("  lever.yawn: 0.1\n", r"errors: unknown parameter 'lever.yawn'; nearest valid names"),
        ("  lever.position.x: 1.0e308\n  lever.position.x: 1.0e308\n", r"appears twice"),
    ],
)
def test_errors_are_strict_numbers_of_known_parameters(
    tmp_path: Path, errors: str, match: str
) -> None:
    with pytest.raises(SceneError, match=match):
        load_world(_world(tmp_path, errors))


def test_the_scene_model_refuses_a_non_positive_size_from_any_path() -> None:
    # Not only a world: a calibration or any with_values call that shrinks a size below 0.
    scene = load_scene("smoke-lever")
    with pytest.raises(SceneError, match=r"calibration: lever\.size\.z must be > 0 m, got -0\.01"):
        scene.with_values({"lever.size.z": -0.01}, where="calibration")
    with pytest.raises(SceneError, match=r"box\.size\.y must be > 0 m, got 0 m"):
        scene.with_offsets({"box.size.y": -0.24})


def test_world_top_level_keys_are_checked(tmp_path: Path) -> None:
    path = tmp_path / "w.yaml"
    path.write_text("scene: smoke-lever\nerorrs: {lever.yaw: 0.1}\n")
    with pytest.raises(SceneError, match=r"unknown field\(s\) \['erorrs'\]; valid: \['descr"):
        load_world(path)
