"""``teletwin console``: its arguments and the refusal of a taken port."""

import socket

import pytest

from teletwin.cli.main import build_parser, main
from teletwin.console.app import check_port_free
from teletwin.errors import ConsoleError


def test_arguments_parse_with_mission_defaults():
    args = build_parser().parse_args(["console", "--mission", "space-ball", "--port", "0"])
    assert (args.mission, args.host, args.port, args.delay) == ("space-ball", "127.0.0.1", 0, None)
    assert args.pixel_ratio is None
    assert build_parser().parse_args(["console", "--pixel-ratio", "0.5"]).pixel_ratio == 0.5


@pytest.mark.parametrize(
    "bad",
    [
        ["--delay", "-1"],
        ["--port", "70000"],
        ["--mission", "moon"],
        ["--pixel-ratio", "0"],
        ["--pixel-ratio", "big"],
    ],
)
def test_bad_arguments_are_refused(bad, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["console", *bad])
    assert "console" in capsys.readouterr().err


def test_a_taken_port_says_what_to_do(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ConsoleError, match=f"--port {port + 1}"):
            check_port_free("127.0.0.1", port)
        # the command exits with a message, it does not crash or move to another port
        assert main(["console", "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"port {port} on 127.0.0.1 is taken" in err
