"""Who may open the console: the token, its cookie, the websocket's origin, --token-file."""

from pathlib import Path

import pytest

from teletwin.console.access import (
    TOKEN_MIN_CHARS,
    allowed_origins,
    cookie_name,
    decide,
    new_token,
    read_token_file,
    start_gated,
)
from teletwin.errors import ConsoleError

TOKEN = "s3cret-token_0123456789"
PORT = 8123
OWN = f"http://127.0.0.1:{PORT}"
WS = {"Upgrade": "websocket", "Host": f"127.0.0.1:{PORT}"}


def _decide(path="/", headers=None, cookies=(), host="127.0.0.1"):
    return decide(
        token=TOKEN, host=host, port=PORT, path=path, headers=headers or {}, cookie_headers=cookies
    )


# ------------------------------------------------------------------------- the page
def test_the_page_needs_the_token():
    refused = _decide("/")
    assert not refused.allowed and "token is needed" in refused.reason
    assert not _decide("/index.html").allowed  # every path, not only /
    wrong = _decide("/?token=guess")
    assert not wrong.allowed and "wrong token" in wrong.reason
    assert not _decide("/?token=").allowed
    assert not _decide(f"/?token={TOKEN[:-1]}").allowed  # a prefix is not the token


def test_the_token_in_the_url_opens_the_page_and_sets_a_cookie_for_this_port():
    d = _decide(f"/?fixedDpr=0.5&token={TOKEN}")
    assert d.allowed
    assert d.set_cookie == f"teletwin-console-{PORT}={TOKEN}; Path=/; HttpOnly; SameSite=Strict"
    again = _decide("/", cookies=[f"other=1; {cookie_name(PORT)}={TOKEN}"])
    assert again.allowed and again.set_cookie is None


def test_a_cookie_of_another_console_or_malformed_is_not_the_token():
    assert not _decide("/", cookies=[f"{cookie_name(PORT + 1)}={TOKEN}"]).allowed
    assert not _decide("/", cookies=['"; ===;;\\x00', "=" * 50]).allowed


def test_a_non_ascii_token_is_refused_not_an_exception():
    # hmac.compare_digest raises TypeError on a str that is not ASCII
    assert not _decide("/?token=%C3%A9t%C3%A9").allowed


# ------------------------------------------------------------------------- the websocket
def test_a_websocket_from_a_foreign_page_is_refused_even_with_the_token():
    for origin in ("http://evil.example.com", "null", f"http://127.0.0.1:{PORT + 1}"):
        d = _decide(f"/?token={TOKEN}", {**WS, "Origin": origin})
        assert not d.allowed, origin
        assert f"from {origin} is refused" in d.reason


def test_the_console_s_own_page_opens_the_websocket_with_its_cookie():
    for origin in (OWN, f"http://localhost:{PORT}", f"HTTP://LOCALHOST:{PORT}"):
        d = _decide("/", {**WS, "Origin": origin}, cookies=[f"{cookie_name(PORT)}={TOKEN}"])
        assert d.allowed and d.set_cookie is None, origin
    assert not _decide("/", {**WS, "Origin": OWN}).allowed  # own origin, no token


def test_a_script_without_origin_needs_the_token_alone():
    assert _decide(f"/?token={TOKEN}", WS).allowed
    assert not _decide("/", WS).allowed


def test_a_wildcard_bind_takes_the_page_s_own_host_as_origin():
    lan = {"Upgrade": "websocket", "Host": f"192.168.1.5:{PORT}"}
    path = f"/?token={TOKEN}"
    assert _decide(path, {**lan, "Origin": f"http://192.168.1.5:{PORT}"}, host="0.0.0.0").allowed
    assert not _decide(path, {**lan, "Origin": "http://evil.example.com"}, host="0.0.0.0").allowed


def test_origins_of_each_bind():
    assert allowed_origins("127.0.0.1", 80) == {
        "http://127.0.0.1:80",
        "http://localhost:80",
        "http://[::1]:80",
    }
    assert allowed_origins("10.0.0.7", 80) == {"http://10.0.0.7:80"}
    assert allowed_origins("0.0.0.0", 80) is None


def test_a_new_token_is_long_and_fresh():
    a, b = new_token(), new_token()
    assert a != b and len(a) >= 43
    assert _decide(f"/?token={a}").allowed is False  # not TOKEN


# ------------------------------------------------------------------------- --token-file
def test_the_token_file_gives_the_token(tmp_path):
    f = tmp_path / "token"
    f.write_text(f"  {TOKEN}\n")
    assert read_token_file(f) == TOKEN


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such file"),
        ("", "is empty"),
        ("\n  \n", "is empty"),
        (f"{TOKEN}\n{TOKEN}\n", "more than one line"),
        ("short", f"fewer than {TOKEN_MIN_CHARS}"),
        ("has a space in the token", "only letters, digits"),
        (b"\xff\xfe" + b"a" * 20, "not ASCII"),
        ("a" * 5000, "longer than 4096 bytes"),
    ],
)
def test_a_bad_token_file_is_one_clear_line(tmp_path, content, message):
    f = tmp_path / "token"
    if isinstance(content, bytes):
        f.write_bytes(content)
    elif content is not None:
        f.write_text(content)
    with pytest.raises(ConsoleError, match=message) as exc:
        read_token_file(f)
    assert str(f) in str(exc.value) and "\n" not in str(exc.value)


def test_a_token_file_that_is_a_folder_or_cannot_be_read(tmp_path):
    with pytest.raises(ConsoleError, match="is a folder"):
        read_token_file(tmp_path)
    (tmp_path / "plain").write_text("x")
    with pytest.raises(ConsoleError, match="no such file"):
        read_token_file(tmp_path / "plain" / "token")  # a path through a file
    with pytest.raises(ConsoleError, match="not a regular file"):
        read_token_file(Path("/dev/null"))  # a device (a FIFO would block the start)


# ------------------------------------------------------------------------- the serve hook
def test_start_gated_restores_serve_and_fails_closed_when_viser_does_not_call_it():
    import websockets.asyncio.server as ws_server

    real = ws_server.serve
    stopped = []

    class NotViser:
        def stop(self):
            stopped.append(True)

    with pytest.raises(ConsoleError, match="cannot check its token"):
        start_gated(NotViser, token=TOKEN, host="127.0.0.1")
    assert stopped == [True]
    assert ws_server.serve is real

    def boom():
        raise RuntimeError("viser failed")

    with pytest.raises(RuntimeError):
        start_gated(boom, token=TOKEN, host="127.0.0.1")
    assert ws_server.serve is real
