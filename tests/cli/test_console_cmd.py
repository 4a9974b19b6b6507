"""``teletwin console`` without the console extra: one line saying what to install, before
any session process starts (``make demo`` installs the base package only)."""

import sys

import pytest

import teletwin.console
from teletwin.cli.main import main


def _counting_sessions(started: list[object]) -> type:
    """A stand-in for SessionProcess that appends each started session's config."""

    class Session:
        def __init__(self, config: object) -> None:
            self.config = config

        def start(self) -> None:
            started.append(self.config)

        def stop(self) -> None:
            pass

    return Session


@pytest.mark.parametrize("missing", ["viser", "websockets"])
def test_a_missing_extra_is_one_line_and_starts_nothing(
    missing: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    started: list[object] = []
    monkeypatch.setattr(teletwin.console, "SessionProcess", _counting_sessions(started))
    monkeypatch.setitem(sys.modules, missing, None)  # `import viser` fails, find_spec is None
    assert main(["console", "--port", "0", "--no-record"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"teletwin: error: the console needs {missing} (the console extra)")
    assert "make console" in err[0] and "pip install -e '.[console]'" in err[0]
    assert started == []


def test_a_missing_extra_stops_a_replay_too(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path
) -> None:
    monkeypatch.setitem(sys.modules, "viser", None)
    assert main(["console", "--port", "0", "--replay", str(tmp_path / "none.mcap")]) == 2
    assert "the console needs viser" in capsys.readouterr().err
