"""`teletwin demo`: bad input gets a message and exit code 2, not a traceback."""

import pytest

from teletwin.cli.main import main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["demo", "--delay", "-1"], "delay must be between 0 and 30 s"),
        (["demo", "--smoke", "80"], "smoke density must be between 0 and 50 per metre"),
        (["demo", "--trials", "0"], "--trials must be ≥ 1"),
    ],
)
def test_bad_settings_are_reported(argv: list[str], message: str, tmp_path, capsys) -> None:
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


def test_unknown_mission_lists_the_valid_ones(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["demo", "--mission", "moon-walk"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "smoke-lever" in err and "space-ball" in err


def test_delay_must_be_a_number(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["demo", "--delay", "soon"])
    assert "expected a number" in capsys.readouterr().err
