"""``teletwin console``: the operator console in the browser, on the simulated site.

Runs the mission's simulated site and the master in real time (wall clock) behind the
delayed link, in a process of their own (:class:`~teletwin.console.process.SessionProcess`),
serves the console with viser on 127.0.0.1 by default, prints the URL (with the token a
browser needs to open it, see :mod:`teletwin.console.access`) and runs until Ctrl-C.

With ``--site ENDPOINT`` the console is a master of a ``teletwin site serve`` process instead
(on this machine or another): it commands if nobody does, else it observes until control is
handed over; ``--auth``, ``--tls``, ``--site-id`` and ``--emulate-*`` are those of
``teletwin demo --site``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.util
import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

from teletwin.cli.argtypes import SEED_HELP, bounded, output_dir, seed
from teletwin.cli.link_args import add_emulation, add_identity, emulation, site_endpoint
from teletwin.errors import ConsoleError
from teletwin.missions import get_mission, mission_names

if TYPE_CHECKING:
    from teletwin.console import ConsoleConfig

__all__ = ["register", "run"]


_delay = bounded(float, expected="seconds", name="delay", low=0.0, high=30.0, unit=" s")
_port = bounded(int, expected="a port number", name="port (0: any free port)", low=0, high=65535)
# What `pip install -e '.[console]'` adds (pyproject.toml), imported by the console only.
_CONSOLE_EXTRA = ("viser", "websockets")
_pixel_ratio = bounded(float, expected="a ratio", name="pixel ratio", low=0.1, high=4.0)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "console",
        help="operate the simulated site from the browser",
        description="Run a mission's simulated site and the master in real time and serve the "
        "operator console (viser) in the browser. Prints the URL; Ctrl-C stops it.",
    )
    p.add_argument("--mission", choices=mission_names(), default="smoke-lever", help="mission")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="IP address (or name) of this machine to listen on (default 127.0.0.1: this "
        "machine only; 0.0.0.0: every interface, reachable from the network)",
    )
    p.add_argument("--port", type=_port, default=8080, help="port (default 8080; 0: any free)")
    p.add_argument(
        "--delay",
        type=_delay,
        default=None,
        metavar="S",
        help="one-way link delay in seconds (default: the mission's, 0.1 or 3)",
    )
    p.add_argument(
        "--pixel-ratio",
        type=_pixel_ratio,
        default=None,
        metavar="R",
        help="draw the 3D view at R canvas pixels per CSS pixel (put in the printed URL); "
        "0.5 quarters the work of a browser without a GPU (default: the display's)",
    )
    p.add_argument(
        "--token-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="read the token a browser needs from FILE (one line, at least 16 letters, digits "
        "or - _ . ~; default: a random one per start, printed in the URL)",
    )
    p.add_argument("--seed", type=seed, default=0, help=SEED_HELP)
    p.add_argument(
        "--out",
        type=output_dir,
        default=None,
        metavar="DIR",
        help="run folder the recording goes to, created if missing (default: runs/<timestamp>)",
    )
    p.add_argument(
        "--no-record",
        action="store_true",
        help="do not record the session (default: DIR/console-<mission>-<timestamp>.mcap, "
        "MCAP with Foxglove schemas; `teletwin console --replay FILE` shows it again)",
    )
    p.add_argument(
        "--replay",
        type=Path,
        default=None,
        metavar="FILE",
        help="show a recorded console session instead of running one, with a time slider "
        "(play, pause, scrub); --mission, --delay, --seed and --site are then ignored "
        "(default: run a live session)",
    )
    r = p.add_argument_group(
        "a site on another machine (`teletwin site serve WORLD`, WORLD the --mission's)"
    )
    r.add_argument(
        "--site",
        type=site_endpoint,
        default=None,
        metavar="ENDPOINT",
        help="the site's endpoint, e.g. tcp/127.0.0.1:7447 (default: the embedded site); "
        "this console commands if nobody does, else it observes",
    )
    add_identity(r, side="master")
    add_emulation(p, delay_default="--delay or the mission's τ; 0 adds none")
    p.set_defaults(func=run)


def _record_path(args: argparse.Namespace) -> Path | None:
    """Where the session is recorded: a timestamped file in the run folder, ``--out`` or
    ``runs/<timestamp>`` (made when recording starts); None with ``--no-record``."""
    if getattr(args, "no_record", False):
        return None
    from teletwin.console import recording_path

    now = dt.datetime.now()
    out = getattr(args, "out", None)
    run_dir = Path(out) if out is not None else Path("runs") / now.strftime("%Y%m%d-%H%M%S")
    return recording_path(run_dir, args.mission, now=now)


def _config(args: argparse.Namespace) -> ConsoleConfig:
    """The console's settings from the arguments."""
    from teletwin.console import ConsoleConfig
    from teletwin.missions import RemoteSite

    site_at = getattr(args, "site", None)
    record_path = _record_path(args)
    if site_at is None:
        return ConsoleConfig(
            mission=args.mission, delay_s=args.delay, seed=args.seed, record_path=record_path
        )
    delay_s = args.delay if args.delay is not None else get_mission(args.mission).defaults.delay_s
    emulate = emulation(args, delay_s=delay_s)
    site = RemoteSite(
        endpoint=site_at,
        site_id=args.site_id,
        auth_file=args.auth,
        tls_dir=args.tls,
        emulate=emulate,
        judge=False,
    )
    return ConsoleConfig(
        mission=args.mission,
        delay_s=emulate.delay_s if emulate is not None else 0.0,
        seed=args.seed,
        site=site,
        record_path=record_path,
    )


def _require_console_extra() -> None:
    """Refuse at once when the console extra is missing (``make demo`` installs none),
    before a session process starts and a recording is opened: ``ConsoleApp`` imports
    viser only when it is built, so importing it does not tell.

    Raises:
        ConsoleError: viser or websockets cannot be imported; says how to install them.
    """
    missing = [name for name in _CONSOLE_EXTRA if importlib.util.find_spec(name) is None]
    if missing:
        raise ConsoleError(
            f"the console needs {' and '.join(missing)} (the console extra), not installed in "
            f"{sys.prefix}; install it with `make console` from the repository root (or "
            "`pip install -e '.[console]'` there)"
        )


def run(args: argparse.Namespace, *, ready: threading.Event | None = None) -> int:
    """Start the console; block until Ctrl-C (or ``ready``'s owner sets ``args.stop``)."""
    _require_console_extra()
    from teletwin.console import (
        ConsoleApp,
        SessionProcess,
        bind_warning,
        check_port_free,
        read_token_file,
    )

    token_file = getattr(args, "token_file", None)
    token = read_token_file(token_file) if token_file is not None else None
    replay = getattr(args, "replay", None)
    recorded = None
    if replay is not None:
        from teletwin.clock import WallClock
        from teletwin.console import ReplaySession

        recorded = ReplaySession(replay, wall=WallClock())  # a bad file: one clear line
    check_port_free(args.host, args.port)
    warning = bind_warning(args.host)
    if warning is not None:
        print(f"teletwin: warning: {warning}", file=sys.stderr)
    if recorded is not None:
        span_s = recorded.end_s - recorded.start_s
        start = f"teletwin console replay ({replay}: {recorded.config.mission}, {span_s:.1f} s)"
        return _serve(ConsoleApp, recorded, args, ready, token, start=start)
    config = _config(args)
    session = SessionProcess(config)
    session.start()
    where = "" if config.site is None else f", site {config.site.endpoint}"
    rec = "not recorded" if config.record_path is None else f"recording to {config.record_path}"
    delay_s = session.config.effective_delay_s
    start = f"teletwin console ({args.mission}{where}, delay {delay_s:g} s, {rec})"
    return _serve(ConsoleApp, session, args, ready, token, start=start)


def _serve(
    console_app: Any,
    session: Any,
    args: argparse.Namespace,
    ready: threading.Event | None,
    token: str | None,
    *,
    start: str,
) -> int:
    """Serve ``session`` (started) in the browser; print ``start: URL``; block until Ctrl-C."""
    try:
        app = console_app(
            session,
            host=args.host,
            port=args.port,
            seed=args.seed,
            pixel_ratio=getattr(args, "pixel_ratio", None),
            token=token,
        )
    except BaseException:
        session.stop()
        raise
    app.start()
    print(f"{start}: {app.url}")
    sys.stdout.flush()
    stop = getattr(args, "stop", None) or threading.Event()
    if ready is not None:
        ready.set()
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        if threading.current_thread() is threading.main_thread():
            # A second Ctrl-C must not cut the shutdown short (and leave the site running).
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        app.stop()
    return 0
