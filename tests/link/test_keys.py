"""Deployment keys: certificates that verify against their CA, and TLS that uses them."""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import socket
import stat
import time
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.verification import PolicyBuilder, Store, VerificationError

from teletwin.clock import WallClock
from teletwin.errors import LinkError
from teletwin.link.keys import DEPLOYMENT_FILES, Deployment, write_deployment
from teletwin.link.zenoh_config import TlsFiles, build_zenoh_config, open_zenoh_session
from teletwin.link.zenoh_link import SiteKeys, ZenohEndpoint

NOW = dt.datetime(2026, 12, 15, tzinfo=dt.UTC)


@pytest.fixture(scope="module")
def deployment(tmp_path_factory: pytest.TempPathFactory) -> Deployment:
    # Real now: rustls checks the certificates' validity against this machine's clock.
    now = dt.datetime.now(dt.UTC)
    return write_deployment(tmp_path_factory.mktemp("keys") / "deploy", now=now)


@pytest.fixture(scope="module")
def other_ca(tmp_path_factory: pytest.TempPathFactory) -> Deployment:
    return write_deployment(tmp_path_factory.mktemp("other"), now=dt.datetime.now(dt.UTC))


def load(d: Deployment, name: str) -> x509.Certificate:
    return x509.load_pem_x509_certificate(d.path(name).read_bytes())


def test_it_writes_every_file_with_keys_and_passwords_private(deployment: Deployment) -> None:
    assert sorted(p.name for p in deployment.directory.iterdir()) == sorted(DEPLOYMENT_FILES)
    for name in DEPLOYMENT_FILES:
        mode = stat.S_IMODE(deployment.path(name).stat().st_mode)
        secret = name.endswith((".key", ".auth"))
        assert mode == (0o600 if secret else 0o644), (name, oct(mode))


def test_the_auth_files_hold_random_passwords_the_site_accepts(tmp_path: Path) -> None:
    d = write_deployment(tmp_path / "a", now=NOW, users=("alice", "bob"))
    site_lines = d.path("site.auth").read_text().splitlines()
    assert [ln.split(":")[0] for ln in site_lines] == ["alice", "bob"]
    assert d.path("master.auth").read_text() == site_lines[0] + "\n"
    passwords = [ln.split(":")[1] for ln in site_lines]
    assert passwords[0] != passwords[1]
    assert all(len(p) >= 32 for p in passwords)  # 24 random bytes, URL-safe base64
    again = write_deployment(tmp_path / "b", now=NOW, users=("alice", "bob"))
    assert again.path("site.auth").read_text() != d.path("site.auth").read_text()


def test_site_and_master_certificates_verify_against_the_ca(deployment: Deployment) -> None:
    ca = load(deployment, "ca.pem")
    now = dt.datetime.now(dt.UTC)
    store = Store([ca])
    for role in ("site", "master"):
        cert = load(deployment, f"{role}.pem")
        for name in (x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))):
            server = PolicyBuilder().store(store).time(now).build_server_verifier(name)
            chain = server.verify(cert, [])
            assert chain[-1] == ca
        client = PolicyBuilder().store(store).time(now).build_client_verifier()
        assert client.verify(cert, []).chain[-1] == ca
        # The private key on disk is the certificate's.
        key = serialization.load_pem_private_key(deployment.path(f"{role}.key").read_bytes(), None)
        assert isinstance(key, ec.EllipticCurvePrivateKey)
        assert key.public_key() == cert.public_key()


def test_a_certificate_of_another_ca_does_not_verify(
    deployment: Deployment, other_ca: Deployment
) -> None:
    store = Store([load(deployment, "ca.pem")])
    verifier = (
        PolicyBuilder()
        .store(store)
        .time(dt.datetime.now(dt.UTC))
        .build_server_verifier(x509.DNSName("localhost"))
    )
    with pytest.raises(VerificationError):
        verifier.verify(load(other_ca, "site.pem"), [])


def test_validity_starts_at_now_and_lasts_the_days_asked(tmp_path: Path) -> None:
    d = write_deployment(tmp_path / "v", now=NOW, valid_days=30)
    cert = load(d, "site.pem")
    assert cert.not_valid_before_utc == NOW - dt.timedelta(minutes=1)
    assert cert.not_valid_after_utc == NOW + dt.timedelta(days=30) == d.not_after
    later = NOW + dt.timedelta(days=31)
    verifier = (
        PolicyBuilder()
        .store(Store([load(d, "ca.pem")]))
        .time(later)
        .build_server_verifier(x509.DNSName("localhost"))
    )
    with pytest.raises(VerificationError):
        verifier.verify(cert, [])


def test_a_non_empty_folder_needs_force(tmp_path: Path) -> None:
    d = tmp_path / "k"
    first = write_deployment(d, now=NOW)
    old = first.path("site.auth").read_text()
    with pytest.raises(LinkError, match=r"k: is not empty; use --force"):
        write_deployment(d, now=NOW)
    assert first.path("site.auth").read_text() == old  # nothing was touched
    (d / "notes.txt").write_text("mine")
    write_deployment(d, now=NOW, force=True)
    assert first.path("site.auth").read_text() != old
    assert (d / "notes.txt").read_text() == "mine"
    assert not [p for p in d.iterdir() if p.name.endswith(".tmp")]


def test_a_file_in_place_of_the_folder_or_bad_options_are_clean_errors(tmp_path: Path) -> None:
    f = tmp_path / "f"
    f.write_text("")
    with pytest.raises(LinkError, match=r"f: is a file; expected a folder"):
        write_deployment(f, now=NOW)
    with pytest.raises(LinkError, match=r"f/sub: cannot create the folder \(Not a directory\)"):
        write_deployment(f / "sub", now=NOW)
    with pytest.raises(LinkError, match=r"valid_days=0 must be a whole number of days"):
        write_deployment(tmp_path / "x", now=NOW, valid_days=0)
    with pytest.raises(LinkError, match="must be distinct non-empty names"):
        write_deployment(tmp_path / "x", now=NOW, users=("a:b",))
    with pytest.raises(LinkError, match="timezone-aware"):
        write_deployment(tmp_path / "x", now=dt.datetime(2026, 1, 1))


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_an_unwritable_folder_is_a_clean_error(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(LinkError, match=r"ro: cannot write into the folder"):
            write_deployment(ro, now=NOW)
        with pytest.raises(LinkError, match=r"cannot create the folder"):
            write_deployment(ro / "sub", now=NOW)
    finally:
        ro.chmod(0o700)


# --------------------------------------------------------------------------- Zenoh TLS
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def connects(site_tls: TlsFiles, master_tls: TlsFiles, *, within_s: float) -> bool:
    """Whether a master with ``master_tls`` reaches a site with ``site_tls`` (mutual TLS)."""
    port = free_port()
    keys = SiteKeys("tls")
    with open_zenoh_session(
        build_zenoh_config(listen=[f"tls/127.0.0.1:{port}"], tls=site_tls)
    ) as s_site:
        site = ZenohEndpoint(s_site, keys, role="site", clock=WallClock())
        with open_zenoh_session(
            build_zenoh_config(connect=[f"tls/localhost:{port}"], tls=master_tls)
        ) as s_master:
            master = ZenohEndpoint(s_master, keys, role="master", clock=WallClock())
            try:
                master.wait_for_peer(within_s)
            except LinkError:
                assert site.peers() == 0  # refused on both sides
                return False
            return True


def test_a_tls_session_with_the_deployments_certificates_connects(deployment: Deployment) -> None:
    d = deployment.directory
    assert connects(TlsFiles.in_dir(d, "site"), TlsFiles.in_dir(d, "master"), within_s=20.0)


@pytest.mark.slow  # real TLS sessions, each waiting out a refusal
def test_a_master_certificate_of_another_ca_is_refused(
    deployment: Deployment, other_ca: Deployment
) -> None:
    d, o = deployment.directory, other_ca.directory
    # The master trusts the right CA, but presents a certificate the site's CA did not sign.
    master = TlsFiles(
        root_ca=d / "ca.pem", certificate=o / "master.pem", private_key=o / "master.key"
    )
    assert not connects(TlsFiles.in_dir(d, "site"), master, within_s=3.0)
    # Control: the same set-up with the right certificate connects (the refusal was the CA).
    assert connects(TlsFiles.in_dir(d, "site"), TlsFiles.in_dir(d, "master"), within_s=20.0)


@pytest.mark.slow  # real TLS sessions, each waiting out a refusal
def test_a_site_certificate_of_another_ca_is_refused_by_the_master(
    deployment: Deployment, other_ca: Deployment
) -> None:
    d, o = deployment.directory, other_ca.directory
    site = TlsFiles(root_ca=d / "ca.pem", certificate=o / "site.pem", private_key=o / "site.key")
    t0 = time.monotonic()
    assert not connects(site, TlsFiles.in_dir(d, "master"), within_s=3.0)
    assert time.monotonic() - t0 < 60.0  # bounded: the refusal does not hang
