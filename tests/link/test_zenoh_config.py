"""Zenoh configuration: what teletwin asks of Zenoh, and that Zenoh reads it so."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest
import zenoh

from teletwin.errors import LinkError
from teletwin.link.zenoh_config import (
    TlsFiles,
    UserPassword,
    build_zenoh_config,
    check_endpoint,
    open_zenoh_session,
    read_users,
)


def test_the_config_is_peer_mode_with_explicit_endpoints_scouting_off_and_a_short_lease() -> None:
    cfg = build_zenoh_config(listen=["tcp/127.0.0.1:7447"], lease_s=0.5)
    assert cfg["mode"] == "peer"
    assert cfg["listen"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert cfg["connect"]["endpoints"] == []
    assert cfg["scouting"]["multicast"]["enabled"] is False
    assert cfg["scouting"]["gossip"]["enabled"] is False
    assert cfg["transport"]["link"]["tx"]["lease"] == 500
    assert "auth" not in cfg["transport"]
    # Zenoh itself accepts it, and reads back what was set.
    z = zenoh.Config.from_json5(json.dumps(cfg))
    assert json.loads(z.get_json("scouting/multicast/enabled")) is False
    assert json.loads(z.get_json("transport/link/tx/lease")) == 500


def test_control_priorities_queue_sixteen_batches() -> None:
    # Zenoh's default of 2 batches per priority lost 14-22 of 240 commands sent in bursts of
    # 12 while two CPU hogs ran (a put in DROP mode waits 1 ms for its queue, then drops);
    # with 16 it lost none. Frames keep the default: dropping them under load is right.
    cfg = build_zenoh_config(listen=["tcp/127.0.0.1:7447"])
    z = zenoh.Config.from_json5(json.dumps(cfg))
    sizes = json.loads(z.get_json("transport/link/tx/queue/size"))
    assert (sizes["real_time"], sizes["interactive_high"], sizes["interactive_low"]) == (16,) * 3
    assert sizes["data_low"] == 2


def test_auth_and_tls_land_where_zenoh_reads_them(tmp_path: Path) -> None:
    tls = TlsFiles.in_dir(tmp_path, "site")
    cfg = build_zenoh_config(
        listen=["tls/127.0.0.1:7447"],
        credentials=UserPassword("site", "pw"),
        allowed_users=tmp_path / "site.auth",
        tls=tls,
    )
    assert cfg["transport"]["auth"]["usrpwd"] == {
        "user": "site",
        "password": "pw",
        "dictionary_file": str(tmp_path / "site.auth"),
    }
    t = cfg["transport"]["link"]["tls"]
    assert t["root_ca_certificate"] == str(tmp_path / "ca.pem")
    assert t["listen_certificate"] == str(tmp_path / "site.pem")
    assert t["connect_private_key"] == str(tmp_path / "site.key")
    assert t["enable_mtls"] is True
    z = zenoh.Config.from_json5(json.dumps(cfg))
    assert json.loads(z.get_json("transport/link/tls/enable_mtls")) is True


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"listen": ["udp/127.0.0.1:1"]}, "expected tcp/HOST:PORT or tls/HOST:PORT"),
        ({"listen": ["tcp/127.0.0.1:70000"]}, "expected tcp/HOST:PORT"),
        ({"connect": ["tcp/127.0.0.1"]}, "connect endpoint 'tcp/127.0.0.1' is not valid"),
        ({"listen": ["tls/127.0.0.1:7447"]}, "is tls/ but no certificates"),
        ({"listen": ["tcp/0.0.0.0:7447"]}, "is not loopback; listening on it needs tls/"),
        ({"listen": ["tcp/127.0.0.1:7447"], "lease_s": 5.0}, r"lease_s=5.0 must be .* \[0.1, 1\]"),
        ({}, "at least one listen or connect endpoint"),
    ],
)
def test_config_errors_name_the_endpoint_and_what_is_valid(kwargs: dict, message: str) -> None:
    with pytest.raises(LinkError, match=message):
        build_zenoh_config(**kwargs)


def test_a_non_loopback_listener_is_allowed_when_asked_insecure() -> None:
    cfg = build_zenoh_config(listen=["tcp/0.0.0.0:7447"], insecure=True)
    assert cfg["listen"]["endpoints"] == ["tcp/0.0.0.0:7447"]
    assert check_endpoint("tls/[::1]:7447") == ("tls", "::1", 7447)


def test_credentials_file_must_be_one_user_password_line(tmp_path: Path) -> None:
    good = tmp_path / "master.auth"
    good.write_text("master:s3cret\n")
    assert UserPassword.from_file(good) == UserPassword("master", "s3cret")
    bad = tmp_path / "bad.auth"
    bad.write_text("a:b\nc:d\n")
    with pytest.raises(LinkError, match=r"bad\.auth: expected one line 'user:password'"):
        UserPassword.from_file(bad)
    with pytest.raises(LinkError, match=r"missing\.auth: cannot read"):
        UserPassword.from_file(tmp_path / "missing.auth")


def test_a_port_in_use_is_a_link_error_naming_the_endpoint() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        ep = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        with pytest.raises(LinkError, match="cannot open the Zenoh session"):
            open_zenoh_session(build_zenoh_config(listen=[ep]))


def test_read_users_lists_the_dictionarys_names_and_names_a_bad_line(tmp_path: Path) -> None:
    good = tmp_path / "site.auth"
    good.write_text("ann:pw1\n\nbo:pw2\n")
    assert read_users(good) == ("ann", "bo")
    bad = tmp_path / "bad.auth"
    bad.write_text("ann:pw1\nbo\n")
    with pytest.raises(LinkError, match=r"bad\.auth:2: expected 'user:password'"):
        read_users(bad)


def test_access_control_needs_the_allowed_users_file(tmp_path: Path) -> None:
    acl = {"enabled": True, "default_permission": "deny"}
    with pytest.raises(LinkError, match=r"needs an allowed-users file \(site\.auth\)"):
        build_zenoh_config(listen=["tcp/127.0.0.1:7447"], access_control=acl)
    cfg = build_zenoh_config(
        listen=["tcp/127.0.0.1:7447"], access_control=acl, allowed_users=tmp_path / "site.auth"
    )
    assert cfg["access_control"] == acl
