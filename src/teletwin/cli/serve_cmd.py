"""``teletwin site serve WORLD --listen ENDPOINT``: the simulated site as its own process.

Prints ``site ready on ENDPOINT`` (flushed) once masters can connect, then runs on the wall
clock until SIGINT or SIGTERM; what happens to control goes to stderr.
"""

from __future__ import annotations

import argparse
import datetime as dt
import logging
import signal
import sys
from pathlib import Path
from types import FrameType

from teletwin.cli.argtypes import SEED_HELP, bounded, output_dir, seed
from teletwin.cli.link_args import add_emulation, add_identity, emulation, site_endpoint

__all__ = ["register"]

_watchdog = bounded(float, expected="seconds", name="watchdog", low=0.1, high=10.0, unit=" s")
_offset = bounded(float, expected="seconds", name="clock offset", low=-1e6, high=1e6, unit=" s")
_rate = bounded(float, expected="hertz", name="state rate", low=1.0, high=1000.0, unit=" Hz")


def _users(text: str) -> tuple[str, ...]:
    users = tuple(u.strip() for u in text.split(",") if u.strip())
    if not users:
        raise argparse.ArgumentTypeError("give one or more user names, comma-separated")
    return users


def _record_path(args: argparse.Namespace) -> Path | None:
    """A timestamped file in ``--out`` (default ``runs/<timestamp>``); None: --no-record."""
    if getattr(args, "no_record", False):
        return None
    from teletwin.missions import site_recording_path

    now = dt.datetime.now()
    out = getattr(args, "out", None)
    run_dir = Path(out) if out is not None else Path("runs") / now.strftime("%Y%m%d-%H%M%S")
    return site_recording_path(run_dir, args.world, now=now)


def _serve(args: argparse.Namespace) -> int:
    from teletwin.missions import ServeConfig, ServedSite
    from teletwin.scene import load_world

    config = ServeConfig(
        listen=tuple(args.listen),
        site_id=args.site_id,
        auth_file=args.auth,
        tls_dir=args.tls,
        insecure=args.insecure,
        commanders=args.commanders or (),
        observers=args.observers or (),
        judges=args.judges or (),
        seed=args.seed,
        watchdog_s=args.watchdog,
        state_rate_hz=args.state_rate,
        clock_offset_s=args.clock_offset,
        emulate=emulation(args, delay_s=0.0),
        record_path=_record_path(args),
    )
    world = load_world(args.world)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    stopping: list[int] = []

    def stop(signum: int, _frame: FrameType | None) -> None:
        stopping.append(signum)

    served = ServedSite(world, config)
    if config.record_path is not None:
        print(f"site recording to {config.record_path}", file=sys.stderr, flush=True)
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for endpoint in served.endpoints:
            print(f"site ready on {endpoint}", flush=True)
        served.run(stop=lambda: bool(stopping))
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        g = served.server.guard.stats()
        served.close()
        print(
            f"site stopped: {g.accepted} commands accepted, {g.dropped_total} dropped, "
            f"{g.watchdog_trips} watchdog holds",
            file=sys.stderr,
        )
    return 0


def register(sites: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``site serve`` to the ``teletwin site`` subcommands."""
    v = sites.add_parser(
        "serve",
        help="run the simulated site as its own process, for masters on other machines",
        description="Run the simulated site on the wall clock behind a Zenoh endpoint. "
        "Masters connect with `teletwin demo --site ENDPOINT` or `teletwin console --site "
        "ENDPOINT`; one commands at a time, the others observe. Prints 'site ready on "
        "ENDPOINT' when it accepts masters; stop it with Ctrl-C.",
    )
    v.add_argument("world", help="world file, or built-in scene name for its default world")
    v.add_argument(
        "--listen",
        type=site_endpoint,
        action="append",
        required=True,
        metavar="ENDPOINT",
        help="where masters connect, e.g. tcp/127.0.0.1:7447 (repeat for several); "
        "anything but loopback needs --tls and --auth, or --insecure",
    )
    add_identity(v, side="site")
    v.add_argument(
        "--commanders",
        type=_users,
        default=None,
        metavar="USERS",
        help="users of --auth who may command, comma-separated (default: all of them)",
    )
    v.add_argument(
        "--observers",
        type=_users,
        default=None,
        metavar="USERS",
        help="users of --auth who may only watch (default: none)",
    )
    v.add_argument(
        "--judges",
        type=_users,
        default=None,
        metavar="USERS",
        help="users who may also read the simulated site's ground truth, for a demo's referee "
        "(default: the commanders)",
    )
    v.add_argument(
        "--insecure",
        action="store_true",
        help="allow a listener beyond loopback without TLS and a password",
    )
    v.add_argument(
        "--watchdog",
        type=_watchdog,
        default=0.5,
        metavar="S",
        help="hold the arm when no accepted command came for this long, 0.1 to 10 s (default 0.5)",
    )
    v.add_argument(
        "--state-rate",
        type=_rate,
        default=100.0,
        metavar="HZ",
        help="site states per second, 1 to 1000 (default 100)",
    )
    v.add_argument(
        "--clock-offset",
        type=_offset,
        default=0.0,
        metavar="S",
        help="shift this site's clock by S seconds (to see clock sync at work; default 0)",
    )
    v.add_argument("--seed", type=seed, default=0, help=SEED_HELP)
    v.add_argument(
        "--out",
        type=output_dir,
        default=None,
        metavar="DIR",
        help="run folder the recording goes to, created if missing (default: runs/<timestamp>)",
    )
    v.add_argument(
        "--no-record",
        action="store_true",
        help="do not record (default: DIR/site-<world>-<timestamp>.mcap: what the site sent "
        "and received, its verdicts on commands, and its ground truth on /eval/...)",
    )
    add_emulation(v, delay_default="0")
    v.set_defaults(func=_serve)
