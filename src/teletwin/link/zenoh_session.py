"""Opening a site's or a master's side of the Zenoh link, with authentication and access control.

:func:`listen_site` opens the site's session (listening, with the ``site.auth`` dictionary,
TLS and :func:`site_access_control`), :func:`connect_master` a master's (connecting with its
``master.auth`` and certificates) and waits, bounded, until the site has accepted it —
turning Zenoh's silent refusal into an error that names what to check.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from teletwin.clock import Clock
from teletwin.errors import LinkError
from teletwin.link.zenoh_config import (
    TlsFiles,
    UserPassword,
    build_zenoh_config,
    open_zenoh_session,
    read_users,
)
from teletwin.link.zenoh_link import SiteKeys, ZenohEndpoint

__all__ = ["connect_master", "listen_site", "site_access_control"]


def site_access_control(
    keys: SiteKeys,
    *,
    commanders: Sequence[str],
    observers: Sequence[str] = (),
    judges: Sequence[str] = (),
) -> dict[str, Any]:
    """Zenoh access control for the site's session: who may put and subscribe on what.

    Everything not allowed is denied. A commander may put on the command and request keys
    (which master of them commands the arm at a time is the site's arbitration, see
    :mod:`teletwin.link.control`) and subscribe
    to the observations; an observer may only subscribe to the observations; anyone else
    (another user in ``site.auth``) nothing. Nobody may put on the observation or evaluation
    keys, nor subscribe to the evaluation keys, through the site. Zenoh applies it on the
    site's side of each connection (``ingress`` for what a master sends, ``egress`` for what
    the site forwards), keyed by the usrpwd user name a master authenticated with. Both may
    show their presence (a liveliness token) and see the site's. A *judge* (a commander or
    observer also named in ``judges``) may besides subscribe to the evaluation keys, the
    simulated site's ground truth that a demo's referee reads; no other master can.

    Raises:
        LinkError: if no commander is named, a name is repeated, one is both, or a judge is
            neither.
    """
    commanders, observers, judges = tuple(commanders), tuple(observers), tuple(judges)
    everyone = commanders + observers
    if not commanders or len(set(everyone)) != len(everyone):
        raise LinkError(
            f"access control needs at least one commander and distinct names; got commanders "
            f"{list(commanders)}, observers {list(observers)}"
        )
    strangers = [j for j in judges if j not in everyone]
    if strangers:
        raise LinkError(f"judges {strangers} must be commanders or observers too")
    observations = [keys.state, keys.event, keys.images, keys.rgbd]

    def rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
        return {
            "id": rule_id,
            "permission": "allow",
            "flows": [flow],
            "messages": messages,
            "key_exprs": key_exprs,
        }

    watch_tokens = ["declare_liveliness_subscriber", "liveliness_query"]
    rules = [
        rule("commands-in", "ingress", ["put"], [keys.cmd, keys.req]),
        rule("command-subscriber-out", "egress", ["declare_subscriber"], [keys.cmd, keys.req]),
        rule("observation-subscribers-in", "ingress", ["declare_subscriber"], observations),
        rule("observations-out", "egress", ["put"], observations),
        # Presence (teletwin.link.presence): each side's token, and watching the other's.
        rule("site-token-out", "egress", ["liveliness_token"], [keys.alive_site]),
        rule("site-token-watch-in", "ingress", watch_tokens, [keys.alive_site]),
        rule("master-tokens-in", "ingress", ["liveliness_token"], [keys.alive_masters]),
        rule("master-tokens-watch-out", "egress", watch_tokens, [keys.alive_masters]),
    ]
    watch = [r["id"] for r in rules if r["id"] not in ("commands-in", "command-subscriber-out")]
    subjects = [{"id": "commanders", "usernames": list(commanders)}]
    policies = [{"id": "commanders", "rules": [r["id"] for r in rules], "subjects": ["commanders"]}]
    if observers:
        subjects.append({"id": "observers", "usernames": list(observers)})
        policies.append({"id": "observers", "rules": watch, "subjects": ["observers"]})
    if judges:
        rules += [
            rule("eval-subscribers-in", "ingress", ["declare_subscriber"], [keys.evals]),
            rule("eval-out", "egress", ["put"], [keys.evals]),
        ]
        subjects.append({"id": "judges", "usernames": list(dict.fromkeys(judges))})
        policies.append(
            {"id": "judges", "rules": ["eval-subscribers-in", "eval-out"], "subjects": ["judges"]}
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def listen_site(
    listen: Sequence[str],
    *,
    site_id: str,
    clock: Clock,
    allowed_users: Path | None = None,
    tls_dir: Path | None = None,
    insecure: bool = False,
    commanders: Sequence[str] | None = None,
    observers: Sequence[str] = (),
    judges: Sequence[str] = (),
) -> ZenohEndpoint:
    """Open the site's side: listen on ``listen`` for masters.

    Args:
        listen: Zenoh endpoints (``tcp/127.0.0.1:7447``, ``tls/host:port``).
        site_id: the site's id (the keys' prefix).
        clock: stamps arrivals.
        allowed_users: the ``site.auth`` dictionary of masters accepted (usrpwd); None accepts
            any master that reaches the endpoint.
        tls_dir: a ``teletwin keys init`` folder (``ca.pem``, ``site.pem``, ``site.key``).
        insecure: allow a non-loopback listener without TLS and ``allowed_users``.
        commanders: users of ``allowed_users`` who may command (:func:`site_access_control`);
            None: no access control, every authenticated master may command.
        observers: users of ``allowed_users`` who may only watch.
        judges: commanders or observers who may also read the ground truth (eval keys).

    Raises:
        LinkError: on a bad endpoint or site id, a commander or observer not in
            ``allowed_users``, access control without ``allowed_users``, or if the session
            cannot open.
    """
    keys = SiteKeys(site_id)
    tls = TlsFiles.in_dir(tls_dir, "site") if tls_dir is not None else None
    for path in (allowed_users, *(() if tls is None else (tls.root_ca, tls.certificate))):
        _check_readable(path)
    acl = None
    if commanders is not None:
        if allowed_users is None:
            raise LinkError("commanders and observers are users of site.auth: give --auth too")
        known = read_users(allowed_users)
        missing = [u for u in (*commanders, *observers, *judges) if u not in known]
        if missing:
            raise LinkError(f"{allowed_users}: has no user(s) {missing}; it has {list(known)}")
        acl = site_access_control(keys, commanders=commanders, observers=observers, judges=judges)
    config = build_zenoh_config(
        listen=listen, allowed_users=allowed_users, tls=tls, insecure=insecure, access_control=acl
    )
    return ZenohEndpoint(
        open_zenoh_session(config), keys, role="site", clock=clock, owns_session=True
    )


def connect_master(
    site: str,
    *,
    site_id: str,
    clock: Clock,
    auth_file: Path | None = None,
    tls_dir: Path | None = None,
    timeout_s: float = 10.0,
) -> ZenohEndpoint:
    """Open a master's side, connected to the site at endpoint ``site``.

    Args:
        site: the site's Zenoh endpoint.
        site_id: the site's id.
        clock: stamps arrivals.
        auth_file: a ``master.auth`` file (one ``user:password`` line).
        tls_dir: a folder with ``ca.pem``, ``master.pem`` and ``master.key``.
        timeout_s: how long to wait for the site, wall seconds.

    Raises:
        LinkError: ``not connected to the site at ENDPOINT within N s: check …`` when the
            site did not accept this master in time (not running, wrong password, certificate
            of another CA); the session is closed then.
    """
    keys = SiteKeys(site_id)
    credentials = UserPassword.from_file(auth_file) if auth_file is not None else None
    tls = TlsFiles.in_dir(tls_dir, "master") if tls_dir is not None else None
    if tls is not None:
        for path in (tls.root_ca, tls.certificate, tls.private_key):
            _check_readable(path)
    config = build_zenoh_config(connect=[site], credentials=credentials, tls=tls)
    endpoint = ZenohEndpoint(
        open_zenoh_session(config), keys, role="master", clock=clock, owns_session=True
    )
    causes = ["that it is running and listens there"]
    if credentials is not None:
        causes.append(f"the password in {auth_file} (is user {credentials.user!r} in site.auth?)")
    else:
        causes.append("whether the site requires a password (--auth)")
    if tls is not None:
        causes.append(f"that the certificates in {tls_dir} are from the site's CA")
    try:
        endpoint.wait_for_peer(timeout_s, what=f"the site at {site}", check=", ".join(causes))
    except LinkError:
        endpoint.close()
        raise
    return endpoint


def _check_readable(path: Path | None) -> None:
    if path is not None and not Path(path).is_file():
        raise LinkError(f"{path}: no such file")
