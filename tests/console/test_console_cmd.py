"""``teletwin console``: its arguments, a bad host, a taken port, the token file and URL."""

import re
import socket
import threading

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


def _one_error_line(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize(
    ("host", "message"),
    [
        ("256.1.1.1", "--host 256.1.1.1 is not a valid IPv4 address"),
        ("", "--host is empty"),
        ("192.0.2.1", "--host 192.0.2.1 is not an address of this machine"),
    ],
)
def test_a_bad_host_says_what_is_wrong_not_that_the_port_is_taken(capsys, host, message):
    # the port is free: the old message blamed it ("port … is taken (Name or service not known)")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["console", "--host", host, "--port", str(port)]) == 2
    line = _one_error_line(capsys)
    assert message in line and "taken" not in line


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such file"),
        ("", "is empty"),
        ("abc", "the token has 3 characters, fewer than 16"),
    ],
)
def test_a_bad_token_file_is_one_line_naming_it(tmp_path, capsys, content, message):
    f = tmp_path / "token.txt"
    if content is not None:
        f.write_text(content)
    assert main(["console", "--port", "0", "--token-file", str(f)]) == 2
    line = _one_error_line(capsys)
    assert line.startswith(f"teletwin: error: --token-file {f}: {message}")


def test_the_printed_url_carries_the_token_of_the_token_file(tmp_path, capsys):
    import urllib.parse

    token = "operator-token-0123456789"
    f = tmp_path / "token.txt"
    f.write_text(token + "\n")
    args = build_parser().parse_args(
        ["console", "--port", "0", "--token-file", str(f), "--out", str(tmp_path / "run")]
    )
    assert _run_until_ready(args, 120.0) == [0]
    out = capsys.readouterr()
    url = next(ln for ln in out.out.splitlines() if ln.startswith("teletwin console"))
    query = urllib.parse.parse_qs(urllib.parse.urlsplit(url.split(": ", 1)[1]).query)
    assert query["token"] == [token]
    assert "warning" not in out.err  # 127.0.0.1 is not reachable from the network
    # recorded by default, to a timestamped file in the run folder the start line names
    recorded = list((tmp_path / "run").glob("console-smoke-lever-*.mcap"))
    assert len(recorded) == 1
    assert f"recording to {recorded[0]}" in url
    assert re.fullmatch(r"console-smoke-lever-\d{8}-\d{6}\.mcap", recorded[0].name)


def test_site_options_make_a_remote_console_with_the_demos_link_options():
    from teletwin.cli.console_cmd import _config

    parse = build_parser().parse_args
    embedded = _config(parse(["console", "--mission", "space-ball"]))
    assert embedded.site is None and embedded.delay_s is None  # as without --site, always
    args = parse(["console", "--site", "tcp/127.0.0.1:7447", "--site-id", "lab", "--seed", "3"])
    cfg = _config(args)
    assert cfg.site is not None
    assert (cfg.site.endpoint, cfg.site.site_id, cfg.site.judge) == (
        "tcp/127.0.0.1:7447",
        "lab",
        False,
    )
    # the link emulates the mission's τ by default (smoke-lever: 0.1 s), as demo --site does
    assert cfg.site.emulate is not None and cfg.site.emulate.delay_s == 0.1
    assert cfg.delay_s == 0.1 and cfg.seed == 3
    slow = _config(
        parse(["console", "--site", "tls/10.0.0.2:7447", "--emulate-delay", "0",
               "--emulate-bandwidth", "125000"])
    )  # fmt: skip
    assert slow.site is not None and slow.site.emulate is not None
    assert slow.site.emulate.bandwidth_bytes_per_s == 125000.0 and slow.delay_s == 0.0
    bare = _config(parse(["console", "--site", "tcp/127.0.0.1:7447", "--emulate-delay", "0"]))
    assert bare.site is not None and bare.site.emulate is None and bare.delay_s == 0.0


@pytest.mark.parametrize("bad", ["127.0.0.1:7447", "udp/127.0.0.1:7447", "tcp/host:0"])
def test_a_bad_site_endpoint_is_refused_naming_the_syntax(bad, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["console", "--site", bad])
    assert "use tcp/HOST:PORT or tls/HOST:PORT" in capsys.readouterr().err


def test_no_record_turns_recording_off_and_the_default_is_a_timestamped_file():
    from teletwin.cli.console_cmd import _config

    parse = build_parser().parse_args
    assert _config(parse(["console", "--no-record"])).record_path is None
    path = _config(parse(["console", "--mission", "space-ball"])).record_path
    assert path is not None and path.parent.parent.name == "runs"
    assert re.fullmatch(r"console-space-ball-\d{8}-\d{6}\.mcap", path.name)
    assert path.parent.name == path.name.removeprefix("console-space-ball-").removesuffix(".mcap")
    assert not path.parent.exists()  # made when the console starts recording, not before


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "cannot replay {f}: cannot open the recording {f}"),
        (b"not an mcap file at all", "cannot replay {f}: {f} is not an MCAP recording"),
    ],
)
def test_replay_of_a_bad_file_fails_with_one_clear_line(tmp_path, capsys, content, message):
    f = tmp_path / "bad.mcap"
    if content is not None:
        f.write_bytes(content)
    assert main(["console", "--replay", str(f), "--port", "0"]) == 2
    line = _one_error_line(capsys)
    assert line.startswith("teletwin: error: " + message.format(f=f)), line


def test_replay_of_a_recording_that_is_not_a_consoles_says_so(tmp_path, capsys):
    from teletwin.record import Recorder

    f = tmp_path / "other.mcap"
    with Recorder.open(f) as rec:
        rec.event(0.0, "a mission's recording, not a console's")
    assert main(["console", "--replay", str(f), "--port", "0"]) == 2
    line = _one_error_line(capsys)
    assert line == (
        f"teletwin: error: cannot replay {f}: it is not a recording of `teletwin console` "
        "(no /console/settings or /console/view messages)"
    )


def test_replay_of_a_console_recording_serves_it_and_names_it(tmp_path, capsys):

    from teletwin.clock import SimClock
    from teletwin.console.session import ConsoleConfig, ConsoleSession

    f = tmp_path / "c.mcap"
    wall = SimClock(100.0)
    cs = ConsoleSession(ConsoleConfig(mission="smoke-lever", record_path=f), wall=wall)
    cs.start(threaded=False)
    for _ in range(200):  # 1 s of session
        wall.advance(0.005)
        cs.advance()
    cs.stop()
    args = build_parser().parse_args(["console", "--replay", str(f), "--port", "0"])
    assert _run_until_ready(args, 60.0) == [0]
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("teletwin"))
    assert line.startswith(f"teletwin console replay ({f}: smoke-lever, 1.0 s): http://127.0.0.1:")


def _run_until_ready(args, timeout_s: float) -> list[int]:
    """Run the parsed console command in a thread until it says it is ready (at most
    ``timeout_s``), then stop it; its exit codes."""
    args.stop = threading.Event()
    ready = threading.Event()
    codes: list[int] = []
    t = threading.Thread(target=lambda: codes.append(args.func(args, ready=ready)), daemon=True)
    t.start()
    try:
        assert ready.wait(timeout_s), f"the console did not start in {timeout_s:g} s"
    finally:
        args.stop.set()
        t.join(60)
    return codes
