"""Attacks on ``teletwin console`` (issue 10 §2): its options, and clients of a running console.

CLI cases (``argv``): a ``--host`` that is no address (``256.1.1.1``, with the default port
and with ``--port 0``, where the old console retried a thousand ports and then waited
forever), one that is not this machine's, bad ports, and bad ``--token-file``s (an older tree
without the option refusing it as unrecognised is a clean refusal too).

``call`` cases start the console of the attacked tree (``TELETWIN_ATTACK_SRC``) as a
subprocess on a free port of 127.0.0.1, as a user would, and act as clients: a taken port;
a restart right after a stop that had a client connected (its connection in ``TIME_WAIT``);
``GET /`` without the token and with a wrong one; the websocket from a foreign ``Origin``
with the token, and from the console's own origin without it (each refused: clean; served:
silent-wrong, since any page could then move the robot); and the page's own way in (the
printed URL, then the websocket with its cookie: ok). Every wait is bounded.
"""

from __future__ import annotations

import atexit
import http.client
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
from collections.abc import Callable
from pathlib import Path

from bench.hardening.harness import Case, Outcome, run_case

__all__ = ["cases"]

Check = Callable[[subprocess.CompletedProcess[str]], bool]
ROOT = Path(__file__).resolve().parents[2]
_CODE = "import sys; from teletwin.cli.main import main; sys.exit(main())"
_START_S = 120.0  # a console's start (its site process, MuJoCo) on a loaded 2-core machine
_IO_S = 5.0


def _attack_src() -> Path:
    return Path(os.environ.get("TELETWIN_ATTACK_SRC", str(ROOT / "src")))


def _last_line_has(*words: str, without: tuple[str, ...] = ()) -> Check:
    def check(proc: subprocess.CompletedProcess[str]) -> bool:
        lines = proc.stderr.strip().splitlines()
        last = lines[-1] if lines else ""
        return all(w in last for w in words) and not any(w in last for w in without)

    return check


def _token_file_refused(reason: str) -> Check:
    """The file and ``reason`` named — or, in a tree without ``--token-file``, the option
    refused as unrecognised (clean: it promises nothing)."""

    def check(proc: subprocess.CompletedProcess[str]) -> bool:
        last = (proc.stderr.strip().splitlines() or [""])[-1]
        return ("--token-file" in last and reason in last) or "unrecognized arguments" in last

    return check


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ------------------------------------------------------------------------- a running console
class _Console:
    """``teletwin console --port PORT`` of the attacked tree, in its own process group."""

    def __init__(self, port: int, cwd: Path) -> None:
        env = {**os.environ, "PYTHONPATH": str(_attack_src()), "MUJOCO_GL": "egl"}
        self.port = port
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-c", _CODE, "console", "--port", str(port)],
            cwd=cwd,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            errors="replace",
            start_new_session=True,  # its site process goes with it
        )
        atexit.register(self.kill)
        self.lines: queue.Queue[str] = queue.Queue()
        self.err: list[str] = []
        threading.Thread(target=self._read, args=(self.proc.stdout, True), daemon=True).start()
        threading.Thread(target=self._read, args=(self.proc.stderr, False), daemon=True).start()
        self.url: str | None = None

    def _read(self, stream, out: bool) -> None:
        for line in stream:
            (self.lines.put if out else self.err.append)(line.rstrip("\n"))

    def wait_url(self) -> str | None:
        """The printed URL, or None if the console exited or took longer than _START_S."""
        end = time.monotonic() + _START_S
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                if self.proc.poll() is not None:
                    return None
                continue
            if line.startswith("teletwin console") and "http://" in line:
                self.url = line[line.index("http://") :].strip()
                return self.url
        return None

    def stop(self) -> None:
        """Ctrl-C, as a user stops it; killed if it takes over 30 s."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.kill()

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)


def _get(port: int, path: str, headers: dict[str, str] | None = None):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=_IO_S)
    try:
        conn.request("GET", path, headers=headers or {})
        r = conn.getresponse()
        r.read()
        return r.status, r.getheader("Set-Cookie")
    finally:
        conn.close()


def _websocket(port: int, path: str, origin: str | None, headers: dict[str, str] | None = None):
    """ "open" if the handshake succeeds and a first message arrives, else the HTTP status."""
    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    try:
        with connect(
            f"ws://127.0.0.1:{port}{path}",
            origin=origin,  # type: ignore[arg-type]
            additional_headers=headers,
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            open_timeout=_IO_S,
        ) as ws:
            ws.recv(timeout=_IO_S)
            return "open"
    except InvalidStatus as exc:
        return exc.response.status_code


class _Shared:
    """One console for the client cases of one run: started by the first, stopped by the
    last (and at exit, whatever happens between)."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.console: _Console | None = None
        self.failure: Outcome = "hang"

    def get(self) -> _Console | None:
        """The running console, or None (then :attr:`failure` says how its start failed)."""
        if self.console is None:
            self.console = _Console(_free_port(), self.tmp)
            if self.console.wait_url() is None:
                running = self.console.proc.poll() is None
                self.console.kill()
                err = "\n".join(self.console.err)
                self.failure = (
                    "traceback" if "Traceback" in err else "hang" if running else "silent_wrong"
                )
        return self.console if self.console.url else None

    def stop(self) -> None:
        if self.console is not None:
            self.console.stop()
            self.console = None


def _path_and_token(url: str) -> tuple[str, str | None]:
    parts = urllib.parse.urlsplit(url)
    token = urllib.parse.parse_qs(parts.query).get("token", [None])[0]
    return (parts.path or "/") + (f"?{parts.query}" if parts.query else ""), token


def _refused(status: object) -> Outcome:
    return "clean" if status == 403 else "silent_wrong"


def _client_cases(tmp: Path) -> list[Case]:
    shared = _Shared(tmp)

    def case(fn: Callable[[_Console], Outcome], *, last: bool = False) -> Callable[[], Outcome]:
        def run() -> Outcome:
            try:
                console = shared.get()
                if console is None:
                    return shared.failure
                return fn(console)
            finally:
                if last:
                    shared.stop()

        return run

    def get_without_token(c: _Console) -> Outcome:
        return _refused(_get(c.port, "/")[0])

    def get_wrong_token(c: _Console) -> Outcome:
        return _refused(_get(c.port, "/?token=guess-0123456789abcdef")[0])

    def ws_foreign_origin(c: _Console) -> Outcome:
        _, token = _path_and_token(c.url or "")
        query = f"/?token={token}" if token else "/"
        return _refused(_websocket(c.port, query, "http://evil.example.com"))

    def ws_without_token(c: _Console) -> Outcome:
        return _refused(_websocket(c.port, "/", f"http://127.0.0.1:{c.port}"))

    def the_page_s_own_way(c: _Console) -> Outcome:
        path, _ = _path_and_token(c.url or "")
        status, cookie = _get(c.port, path)
        if status != 200:
            return "silent_wrong"
        headers = {"Cookie": cookie.split(";", 1)[0]} if cookie else None
        ok = _websocket(c.port, "/", f"http://127.0.0.1:{c.port}", headers) == "open"
        return "ok" if ok else "silent_wrong"

    return [
        Case("GET / without the token", call=case(get_without_token)),
        Case("GET /?token=wrong", call=case(get_wrong_token)),
        Case("websocket, Origin evil.example.com, token", call=case(ws_foreign_origin)),
        Case("websocket, own Origin, no token", call=case(ws_without_token)),
        Case(
            "printed URL, then websocket with its cookie", call=case(the_page_s_own_way, last=True)
        ),
    ]


# ------------------------------------------------------------------------- port cases
def _taken_port(tmp: Path) -> Outcome:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        check = _last_line_has(f"port {port} on 127.0.0.1 is taken", f"--port {port + 1}")
        case = Case("taken", argv=("console", "--port", str(port)), check=check, timeout_s=60)
        return run_case(case, src=_attack_src(), cwd=tmp)[0]


def _restart_after_stop(tmp: Path) -> Outcome:
    """Stop a console that served a client, start one on the same port at once: it must
    start (the old probe called the port taken while its connections were in TIME_WAIT)."""
    port = _free_port()
    first = _Console(port, tmp)
    try:
        url = first.wait_url()
        if url is None:
            return "traceback" if "Traceback" in "\n".join(first.err) else "hang"
        _get(port, _path_and_token(url)[0])  # the server closes the reply's connection
    finally:
        first.stop()
    second = _Console(port, tmp)
    try:
        if second.wait_url() is not None:
            return "ok"
        err = "\n".join(second.err)
        if "Traceback" in err:
            return "traceback"
        return "silent_wrong" if second.proc.poll() is not None else "hang"
    finally:
        second.stop()


# ------------------------------------------------------------------------- all
def cases(tmp: Path) -> list[Case]:
    empty = tmp / "empty-token"
    empty.write_text("")
    short = tmp / "short-token"
    short.write_text("abc\n")
    two = tmp / "two-lines"
    two.write_text("a" * 20 + "\n" + "b" * 20 + "\n")
    spaced = tmp / "spaced-token"
    spaced.write_text("my secret token is long\n")
    port = str(_free_port())
    host = "--host"
    not_host = ("taken",)
    out: list[Case] = [
        Case("--host 256.1.1.1", ("console", host, "256.1.1.1"),
             check=_last_line_has("--host", "256.1.1.1", without=not_host), timeout_s=30),
        Case("--host 256.1.1.1 --port 0", ("console", host, "256.1.1.1", "--port", "0"),
             check=_last_line_has("--host", "256.1.1.1", without=not_host), timeout_s=30),
        Case("--host 1.2.3", ("console", host, "1.2.3", "--port", port),
             check=_last_line_has("--host", "1.2.3", without=not_host), timeout_s=30),
        Case("--host ''", ("console", host, "", "--port", port),
             check=_last_line_has("--host", without=not_host), timeout_s=30),
        Case("--host 'my host'", ("console", host, "my host", "--port", port),
             check=_last_line_has("--host", "my host", without=not_host), timeout_s=30),
        Case("--host 192.0.2.1 (not this machine)", ("console", host, "192.0.2.1", "--port", port),
             check=_last_line_has("192.0.2.1", "not an address of this machine"), timeout_s=30),
        Case("--port -1", ("console", "--port", "-1"), check=_last_line_has("--port")),
        Case("--port 65536", ("console", "--port", "65536"), check=_last_line_has("--port")),
        Case("--port abc", ("console", "--port", "abc"), check=_last_line_has("--port")),
        Case("--port 1.5", ("console", "--port", "1.5"), check=_last_line_has("--port")),
        Case("--token-file missing", ("console", "--port", "0", "--token-file", str(tmp / "nope")),
             check=_token_file_refused("no such file"), timeout_s=30),
        Case("--token-file empty", ("console", "--port", "0", "--token-file", str(empty)),
             check=_token_file_refused("is empty"), timeout_s=30),
        Case("--token-file a folder", ("console", "--port", "0", "--token-file", str(tmp)),
             check=_token_file_refused("is a folder"), timeout_s=30),
        Case("--token-file short", ("console", "--port", "0", "--token-file", str(short)),
             check=_token_file_refused("fewer than 16"), timeout_s=30),
        Case("--token-file two lines", ("console", "--port", "0", "--token-file", str(two)),
             check=_token_file_refused("more than one line"), timeout_s=30),
        Case("--token-file with spaces", ("console", "--port", "0", "--token-file", str(spaced)),
             check=_token_file_refused("only letters, digits"), timeout_s=30),
        Case("--token-file /dev/null", ("console", "--port", "0", "--token-file", "/dev/null"),
             check=_token_file_refused("not a regular file"), timeout_s=30),
    ]  # fmt: skip
    out.append(Case("a taken port", call=lambda: _taken_port(tmp)))
    out.append(
        Case("restart at once after a stop with a client", call=lambda: _restart_after_stop(tmp))
    )
    out += _client_cases(tmp)
    return out
