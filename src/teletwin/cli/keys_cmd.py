"""``teletwin keys init DIR``: the CA, certificates and passwords of a two-machine deployment.

Writes ``ca.pem``/``ca.key`` (the deployment's certificate authority), ``site.pem``/``site.key``
and ``master.pem``/``master.key`` (signed by it, valid for ``localhost``, 127.0.0.1 and ::1),
``site.auth`` (the site's list of allowed masters, ``user:password`` lines, for
``--auth`` on the site) and ``master.auth`` (the first master's ``user:password``, for
``--auth`` on the master). Keys and password files are readable by their owner only. Copy
``ca.pem``, ``master.*`` and ``master.auth`` to the master's machine; the rest stays on the
site's.
"""

from __future__ import annotations

import argparse
import datetime as dt
from pathlib import Path

from teletwin.cli.argtypes import bounded

__all__ = ["register"]


def _init(args: argparse.Namespace) -> int:
    from teletwin.link import DEPLOYMENT_FILES, write_deployment

    deployment = write_deployment(
        Path(args.dir),
        now=dt.datetime.now(dt.UTC),
        valid_days=args.valid_days,
        users=args.user or ("master",),
        force=args.force,
    )
    print(f"wrote {len(DEPLOYMENT_FILES)} files to {deployment.directory}:")
    for name in DEPLOYMENT_FILES:
        print(f"  {deployment.path(name)}")
    print(
        f"masters allowed: {', '.join(deployment.users)}; certificates valid until "
        f"{deployment.not_after:%Y-%m-%d %H:%M} UTC"
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``keys`` command to the ``teletwin`` sub-parsers."""
    p = sub.add_parser("keys", help="write the CA, certificates and passwords of a deployment")
    s = p.add_subparsers(dest="keys_cmd", required=True)
    i = s.add_parser(
        "init",
        help="write a CA, site and master certificates, site.auth and master.auth into DIR",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    i.add_argument("dir", metavar="DIR", help="folder to write (created if missing)")
    i.add_argument(
        "--force",
        action="store_true",
        help="overwrite the deployment files in a folder that is not empty",
    )
    i.add_argument(
        "--valid-days",
        type=bounded(
            int, expected="a whole number of days", name="--valid-days", low=1, high=36500
        ),
        default=365,
        metavar="N",
        help="validity of every certificate, days (default 365)",
    )
    i.add_argument(
        "--user",
        action="append",
        metavar="NAME",
        help="a master allowed in site.auth; repeat for several; master.auth gets the first "
        "(default: one user 'master')",
    )
    i.set_defaults(func=_init)
