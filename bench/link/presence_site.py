"""A site process that only shows its presence and streams states, until it is killed.

``python -m bench.link.presence_site --endpoint EP --templates DIR [--max-s S]``

Listens on EP (``listen_site``), declares the site's liveliness token
(:class:`~teletwin.link.Presence`), prints ``ready`` once a master is connected, then sends
the template SiteState at 100 Hz (a site server's rate). It exits by itself after ``--max-s``
seconds in case nobody kills it.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from bench.link.common import MonotonicClock, load_templates
from teletwin.link import Presence
from teletwin.link.zenoh_session import listen_site


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.link.presence_site")
    p.add_argument("--endpoint", required=True)
    p.add_argument("--site-id", default="bench")
    p.add_argument("--templates", required=True)
    p.add_argument("--max-s", type=float, default=60.0)
    args = p.parse_args(argv)
    clock = MonotonicClock()
    state, _ = load_templates(Path(args.templates))
    ep = listen_site([args.endpoint], site_id=args.site_id, clock=clock)
    presence = Presence(ep.session, ep.keys, role="site", clock=clock)
    try:
        presence.wait(alive=True, timeout_s=30.0)
        print("ready", flush=True)
        end = time.monotonic() + args.max_s
        seq = 0
        while (now := time.monotonic()) < end:
            ep.send(dataclasses.replace(state, seq=seq, t_s=now))
            seq += 1
            ep.receive()
            time.sleep(0.01)
    finally:
        presence.close()
        ep.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
