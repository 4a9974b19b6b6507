"""Opening a side: the site's access control, and the checks listen_site makes first.

The sides talking through these (wrong passwords, ACL-denied puts, TLS with another CA's
certificate) are tested over real processes in ``test_zenoh_link.py``.
"""

from __future__ import annotations

import datetime as dt
import socket
from pathlib import Path

import pytest
import zenoh

from teletwin.clock import WallClock
from teletwin.errors import LinkError
from teletwin.link.keys import write_deployment
from teletwin.link.zenoh_link import SiteKeys
from teletwin.link.zenoh_session import listen_site, site_access_control


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def deployment(tmp_path: Path) -> Path:
    write_deployment(tmp_path, now=dt.datetime.now(dt.UTC), users=("master", "observer"))
    return tmp_path


def test_site_access_control_denies_by_default_and_names_users() -> None:
    keys = SiteKeys("s")
    acl = site_access_control(keys, commanders=["ann"], observers=["bo"])
    assert acl["enabled"] is True
    assert acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["commands-in"]["key_exprs"] == [keys.cmd, keys.req]
    assert rules["commands-in"]["flows"] == ["ingress"]
    assert all(r["permission"] == "allow" for r in rules.values())
    allowed_keys = [k for r in rules.values() for k in r["key_exprs"]]
    assert not any(zenoh.KeyExpr(k).intersects(keys.evals) for k in allowed_keys)
    policies = {p["id"]: set(p["rules"]) for p in acl["policies"]}
    assert "commands-in" in policies["commanders"]
    assert "commands-in" not in policies["observers"]
    assert {s["id"]: s["usernames"] for s in acl["subjects"]} == {
        "commanders": ["ann"],
        "observers": ["bo"],
    }
    with pytest.raises(LinkError, match="at least one commander and distinct names"):
        site_access_control(keys, commanders=["ann"], observers=["ann"])
    with pytest.raises(LinkError, match="at least one commander"):
        site_access_control(keys, commanders=[])


def test_listen_site_checks_the_users_it_is_given(deployment: Path) -> None:
    port = free_port()
    listen = [f"tcp/127.0.0.1:{port}"]
    auth = deployment / "site.auth"
    with pytest.raises(LinkError, match=r"site\.auth: has no user\(s\) \['eve'\]"):
        listen_site(listen, site_id="s", clock=WallClock(), allowed_users=auth, commanders=["eve"])
    with pytest.raises(LinkError, match="give --auth too"):
        listen_site(listen, site_id="s", clock=WallClock(), commanders=["master"])
    with pytest.raises(LinkError, match=r"nothing\.auth: no such file"):
        listen_site(
            listen, site_id="s", clock=WallClock(), allowed_users=deployment / "nothing.auth"
        )
