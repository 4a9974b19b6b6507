"""Where the console may listen: a --host that is an address of this machine, a free port."""

import socket
from pathlib import Path

import pytest

from teletwin.console.listen import (
    bind_warning,
    check_host,
    check_port_free,
    is_loopback,
    is_wildcard,
    netloc,
)
from teletwin.errors import ConsoleError


def test_loopback_and_the_network_warning():
    assert all(is_loopback(h) for h in ("127.0.0.1", "127.0.0.2", "::1", "localhost"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "10.0.0.7", "::", "example.com"))
    assert bind_warning("127.0.0.1") is None
    warning = bind_warning("0.0.0.0")
    assert warning is not None and "reachable from the network" in warning
    assert is_wildcard("0.0.0.0") and is_wildcard("::") and not is_wildcard("127.0.0.1")
    assert netloc("::1", 80) == "[::1]:80" and netloc("127.0.0.1", 80) == "127.0.0.1:80"


@pytest.mark.parametrize(
    ("host", "message"),
    [
        ("", "--host is empty"),
        ("256.1.1.1", "not a valid IPv4 address"),
        ("1.2.3", "not a valid IPv4 address"),
        ("my host", "neither an IP address nor a host name"),
        ("-bad-", "neither an IP address nor a host name"),
    ],
)
def test_a_bad_host_says_what_is_wrong(host, message):
    with pytest.raises(ConsoleError, match=message) as exc:
        check_host(host)
    assert "127.0.0.1" in str(exc.value) and "taken" not in str(exc.value)


def test_a_name_that_does_not_resolve_says_so():
    def no_dns(*_a, **_k):
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")

    with pytest.raises(ConsoleError, match=r"console\.lan cannot be resolved \(Name or service"):
        check_host("console.lan", resolve=no_dns)
    check_host("127.0.0.1", resolve=no_dns)  # an address is not looked up
    check_host("::1", resolve=no_dns)


def test_a_port_is_checked_with_the_host():
    with pytest.raises(ConsoleError, match="not a valid IPv4 address"):
        check_port_free("256.1.1.1", 0)  # port 0 too (viser would retry 1000 times, then hang)
    with pytest.raises(ConsoleError, match="not an address of this machine"):
        check_port_free("192.0.2.1", 0)  # TEST-NET-1: never this machine's
    check_port_free("127.0.0.1", 0)


@pytest.mark.parametrize("reuse", [False, True])
def test_a_port_with_a_listener_is_taken(reuse):
    with socket.socket() as s:
        if reuse:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ConsoleError, match=f"port {port} on 127.0.0.1 is taken"):
            check_port_free("127.0.0.1", port)


def _time_wait_ports() -> set[int]:
    """Local ports with a socket in TIME_WAIT (state 06 of /proc/net/tcp)."""
    ports = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[3] == "06":
            ports.add(int(fields[1].split(":")[1], 16))
    return ports


def test_a_port_whose_last_connection_is_in_time_wait_is_free():
    # A server that closes an accepted connection first leaves it in TIME_WAIT (60 s on
    # Linux): a console stopped with a browser connected. A restart must not call that taken.
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    port = srv.getsockname()[1]
    client = socket.create_connection(("127.0.0.1", port), timeout=5)
    accepted, _ = srv.accept()
    accepted.close()
    assert client.recv(1) == b""  # the server's FIN
    client.close()
    srv.close()
    assert port in _time_wait_ports()
    check_port_free("127.0.0.1", port)
