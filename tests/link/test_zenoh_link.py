"""The Zenoh link: keys, priorities, and master ↔ site over real sessions and processes.

Every wait is bounded; ports are free ports on 127.0.0.1; no scouting (nothing leaves the
machine). Timing is never asserted: only what arrives, in what order, and what is refused.
"""

from __future__ import annotations

import datetime as dt
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from teletwin.clock import WallClock
from teletwin.errors import LinkError
from teletwin.geometry import SE3
from teletwin.link import Command, Event, Received, RgbdFrame, SiteState
from teletwin.link.keys import write_deployment
from teletwin.link.zenoh_config import build_zenoh_config, open_zenoh_session
from teletwin.link.zenoh_link import QOS, SiteKeys, ZenohEndpoint
from teletwin.link.zenoh_session import connect_master

SRC = Path(__file__).resolve().parents[2] / "src"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def command(seq: int, *, mode: str = "move") -> Command:
    return Command(
        seq=seq,
        t_s=float(seq),
        expires_s=float(seq) + 1.0,
        T_world_ee_target=SE3.identity(),
        gripper_target_m=0.04,
        mode=mode,  # type: ignore[arg-type]
    )


def state(seq: int, executed: int | None = None) -> SiteState:
    return SiteState(
        seq=seq,
        t_s=float(seq),
        q_rad=np.zeros(7),
        qd_rad_per_s=np.zeros(7),
        T_world_ee=SE3.identity(),
        gripper_opening_m=0.04,
        finger_force_n=np.zeros(2),
        wrist_wrench_n_nm=np.zeros(6),
        executed_command_seq=executed,
    )


def receive_until(ep: ZenohEndpoint, n: int, timeout_s: float = 10.0) -> list[Received]:
    got: list[Received] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        got += ep.receive()
        time.sleep(0.01)
    return got


# --------------------------------------------------------------------------- keys
def test_keys_live_under_the_site_id_and_the_endpoint_never_reads_ground_truth() -> None:
    k = SiteKeys("lab-1")
    assert (k.cmd, k.state, k.event, k.rgbd) == (
        "teletwin/lab-1/cmd",
        "teletwin/lab-1/state",
        "teletwin/lab-1/event",
        "teletwin/lab-1/rgbd",
    )
    assert k.image("front") == "teletwin/lab-1/image/front"
    assert k.eval("lever.angle_rad") == "teletwin/lab-1/eval/lever.angle_rad"
    assert zenoh.KeyExpr(k.images).includes(k.image("front"))
    for role in ("site", "master"):
        for key in k.incoming(role):  # type: ignore[arg-type]
            assert not zenoh.KeyExpr(key).intersects(k.evals), (role, key)
    assert k.incoming("site") == (k.cmd, k.req)


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "x" * 65, "s p"])
def test_a_bad_site_id_is_refused_with_what_is_valid(bad: str) -> None:
    with pytest.raises(LinkError, match="letters, digits"):
        SiteKeys(bad)


@pytest.mark.parametrize("bad", ["", "a/b", "*", "$x"])
def test_a_camera_name_that_is_not_one_key_chunk_is_refused(bad: str) -> None:
    with pytest.raises(LinkError, match="key chunk"):
        SiteKeys("s").image(bad)


def test_commands_and_states_outrank_frames_and_go_express() -> None:
    # Zenoh's priorities, most urgent first (zenoh.Priority, REAL_TIME = MAX).
    order = [
        zenoh.Priority.REAL_TIME,
        zenoh.Priority.INTERACTIVE_HIGH,
        zenoh.Priority.INTERACTIVE_LOW,
        zenoh.Priority.DATA_HIGH,
        zenoh.Priority.DATA,
        zenoh.Priority.DATA_LOW,
        zenoh.Priority.BACKGROUND,
    ]
    assert order[0] == zenoh.Priority.MAX
    rank = {ch: order.index(q.priority) for ch, q in QOS.items()}
    assert (rank["cmd"], rank["rgbd"]) == (0, 5)
    assert rank["cmd"] < rank["state"] < rank["event"] < rank["rgbd"]
    assert rank["image"] == rank["rgbd"]
    assert QOS["cmd"].express and QOS["state"].express
    # Frames and images block the BulkSender's thread, never the caller (test_bulk_sender).
    assert QOS["rgbd"].block and QOS["image"].block


# --------------------------------------------------------------------------- one process
def test_two_sessions_exchange_commands_and_states_and_drop_garbage() -> None:
    port = free_port()
    keys = SiteKeys("t1")
    clock = WallClock()
    with open_zenoh_session(build_zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])) as s_site:
        site = ZenohEndpoint(s_site, keys, role="site", clock=clock)
        with open_zenoh_session(build_zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s_master:
            master = ZenohEndpoint(s_master, keys, role="master", clock=clock)
            master.wait_for_peer(10.0)
            site.wait_for_peer(10.0, what="a master")
            time.sleep(0.2)  # let the subscriptions propagate (declarations are async)
            master.send(command(0))
            master.send(b"\xc1 not msgpack")
            master.send(command(1))
            got = receive_until(site, 2)
            assert [r.message.seq for r in got] == [0, 1]
            assert all(isinstance(r.message, Command) for r in got)
            deadline = time.monotonic() + 5.0
            while site.decoder.dropped_total == 0 and time.monotonic() < deadline:
                site.receive()
                time.sleep(0.01)
            assert site.decoder.dropped == {"not_msgpack": 1}
            site.send(state(0, executed=1))
            site.send(Event(seq=0, t_s=0.0, name="button.beep"))
            got = receive_until(master, 2)
            assert sorted(type(r.message).__name__ for r in got) == ["Event", "SiteState"]
            assert all(r.arrival_s <= clock.now_s() for r in got)
            with pytest.raises(LinkError, match="a master does not send SiteState"):
                master.send(state(1))
            with pytest.raises(LinkError, match="a site does not send Command"):
                site.send(command(2))
            master.close()
        site.close()


def test_frames_travel_on_their_own_key_at_low_priority() -> None:
    port = free_port()
    keys = SiteKeys("t2")
    clock = WallClock()
    frame = RgbdFrame(
        seq=0,
        t_s=0.0,
        sensor="kinect",
        rgb=np.zeros((48, 64, 3), np.uint8),
        depth=np.ones((48, 64), np.float32),
        K=np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]),
        T_world_sensor=SE3.identity(),
    )
    with (
        open_zenoh_session(build_zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])) as s_site,
        open_zenoh_session(build_zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s_master,
    ):
        site = ZenohEndpoint(s_site, keys, role="site", clock=clock)
        master = ZenohEndpoint(s_master, keys, role="master", clock=clock)
        master.wait_for_peer(10.0)
        got_keys: list[tuple[str, zenoh.Priority]] = []
        spy = s_master.declare_subscriber(
            keys.rgbd, lambda s: got_keys.append((str(s.key_expr), s.priority))
        )
        time.sleep(0.2)
        site.send(frame)
        got = receive_until(master, 1)
        deadline = time.monotonic() + 5.0
        while not got_keys and time.monotonic() < deadline:
            time.sleep(0.01)
        assert isinstance(got[0].message, RgbdFrame)
        np.testing.assert_array_equal(got[0].message.depth, frame.depth)
        assert got_keys == [(keys.rgbd, zenoh.Priority.DATA_LOW)]
        spy.undeclare()


# --------------------------------------------------------------------------- two processes
# The site as its own OS process: echoes each command with a state that names it, until a
# "hold" command or 30 s.
SITE_PROGRAM = """
import sys, time
from pathlib import Path
import numpy as np
import zenoh
from teletwin.clock import WallClock
from teletwin.geometry import SE3
from teletwin.link import Command, SiteState
from teletwin.link.zenoh_session import listen_site

zenoh.try_init_log_from_env()  # RUST_LOG, when the test asks for Zenoh's own log
port, site_id, auth, commanders, observers, tls = sys.argv[1:7]
proto = "tls" if tls != "-" else "tcp"
ep = listen_site([f"{proto}/127.0.0.1:{port}"], site_id=site_id, clock=WallClock(),
                 allowed_users=Path(auth) if auth != "-" else None,
                 tls_dir=Path(tls) if tls != "-" else None,
                 commanders=commanders.split(",") if commanders != "-" else None,
                 observers=observers.split(",") if observers != "-" else ())
print("ready", flush=True)
deadline = time.monotonic() + 30.0
seq = 0
seqs = set()
done = False
while not done and time.monotonic() < deadline:
    for rec in ep.receive():
        cmd = rec.message
        if not isinstance(cmd, Command):
            continue
        seqs.add(cmd.seq)
        ep.send(SiteState(seq=seq, t_s=time.monotonic(), q_rad=np.zeros(7),
                          qd_rad_per_s=np.zeros(7), T_world_ee=SE3.identity(),
                          gripper_opening_m=0.04, finger_force_n=np.zeros(2),
                          wrist_wrench_n_nm=np.zeros(6), executed_command_seq=cmd.seq,
                          holding=cmd.mode == "hold"))
        seq += 1
        done = cmd.mode == "hold"
    time.sleep(0.005)
print(f"commands {seq} seqs {','.join(map(str, sorted(seqs)))} dropped {ep.decoder.dropped_total}",
      flush=True)
time.sleep(0.5)  # let the last state leave before the session closes
ep.close()
"""


def start_site(
    port: int,
    site_id: str,
    auth: Path | None = None,
    *,
    commanders: str = "-",
    observers: str = "-",
    tls_dir: Path | None = None,
    rust_log: str | None = None,
) -> subprocess.Popen[str]:
    env = {"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"}
    roles = (commanders, observers, str(tls_dir or "-"))
    if rust_log is not None:
        env |= {"RUST_LOG": rust_log, "NO_COLOR": "1"}
    return subprocess.Popen(
        [sys.executable, "-c", SITE_PROGRAM, str(port), site_id, str(auth or "-"), *roles],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )


def exchange(master: ZenohEndpoint, n: int, timeout_s: float = 20.0) -> set[int]:
    """Send commands 0..n-1 (resending until each is echoed) then "hold"; seqs echoed."""
    echoed: set[int] = set()
    deadline = time.monotonic() + timeout_s
    while len(echoed) < n and time.monotonic() < deadline:
        for seq in range(n):
            if seq not in echoed:
                master.send(command(seq))
        time.sleep(0.05)
        for rec in master.receive():
            if isinstance(rec.message, SiteState) and rec.message.executed_command_seq is not None:
                echoed.add(rec.message.executed_command_seq)
    master.send(command(n, mode="hold"))
    return echoed


def received(out: str) -> tuple[set[int], int]:
    """The distinct command seqs the site received and its decoder's drops, from its last
    line. Distinct, not counted: under load the master resends a command until it is echoed."""
    words = out.splitlines()[-1].split()
    assert words[0] == "commands" and words[2] == "seqs" and words[4] == "dropped", out
    return {int(x) for x in words[3].split(",") if x}, int(words[5])


def stop(proc: subprocess.Popen[str]) -> str:
    """The site's output once it has ended (killed if still running after 20 s)."""
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate(timeout=10)
    return out


@pytest.fixture
def sites():
    """Start sites with ``sites(port, site_id, auth)``; any left running are killed."""
    started: list[subprocess.Popen[str]] = []

    def start(*args, **kwargs) -> subprocess.Popen[str]:
        started.append(start_site(*args, **kwargs))
        return started[-1]

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)


@pytest.mark.slow  # a site in its own OS process
def test_a_master_and_a_site_in_two_processes_exchange_commands_and_states(sites) -> None:
    port = free_port()
    site = sites(port, "two")
    with open_zenoh_session(build_zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as session:
        master = ZenohEndpoint(session, SiteKeys("two"), role="master", clock=WallClock())
        master.wait_for_peer(20.0)
        assert exchange(master, 5) == {0, 1, 2, 3, 4}
        assert master.decoder.dropped_total == 0
        out = stop(site)
    assert site.returncode == 0, out
    assert out.splitlines()[0] == "ready"
    assert "dropped 0" in out.splitlines()[-1]


@pytest.mark.slow  # a site in its own OS process
def test_a_master_of_another_site_id_sees_nothing_of_this_site(sites) -> None:
    port = free_port()
    site = sites(port, "here")
    with open_zenoh_session(build_zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as session:
        other = ZenohEndpoint(session, SiteKeys("elsewhere"), role="master", clock=WallClock())
        other.wait_for_peer(20.0)
        assert exchange(other, 1, timeout_s=1.5) == set()
        here = ZenohEndpoint(session, SiteKeys("here"), role="master", clock=WallClock())
        assert exchange(here, 1) == {0}
        stop(site)


# --------------------------------------------------------------------------- authentication
@pytest.fixture(scope="module")
def deployment(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("deploy")
    users = ("master", "observer", "guest")
    write_deployment(d, now=dt.datetime.now(dt.UTC), users=users, force=True)
    return d


@pytest.mark.slow  # a site in its own OS process
def test_a_wrong_password_is_refused_at_connect_and_the_right_one_exchanges(
    sites, deployment: Path, tmp_path: Path
) -> None:
    port = free_port()
    site_ep = f"tcp/127.0.0.1:{port}"
    # Zenoh's accept side logs each refusal at debug level: the site's operator can see it.
    site = sites(
        port,
        "auth",
        deployment / "site.auth",
        rust_log="zenoh_transport::unicast::establishment::accept=debug",
    )
    wrong = tmp_path / "wrong.auth"
    wrong.write_text("master:not-the-password\n")
    clock = WallClock()
    with pytest.raises(LinkError) as info:
        connect_master(site_ep, site_id="auth", clock=clock, auth_file=wrong, timeout_s=3.0)
    message = str(info.value)
    assert message.startswith(f"not connected to the site at {site_ep} within 3 s: check ")
    assert f"the password in {wrong} (is user 'master' in site.auth?)" in message
    # Not the password's fault alone: with none at all the site refuses too.
    with pytest.raises(LinkError, match="whether the site requires a password"):
        connect_master(site_ep, site_id="auth", clock=clock, timeout_s=1.0)
    # The same site accepts the right password: the refusals were the credentials.
    with connect_master(
        site_ep, site_id="auth", clock=clock, auth_file=deployment / "master.auth", timeout_s=20.0
    ) as master:
        assert exchange(master, 3) == {0, 1, 2}
        out = stop(site)
    assert "Invalid password" in out
    assert received(out) == ({0, 1, 2, 3}, 0)


@pytest.mark.slow  # a site in its own OS process
def test_a_second_allowed_user_connects_and_an_unknown_one_does_not(
    sites, deployment: Path, tmp_path: Path
) -> None:
    port = free_port()
    site_ep = f"tcp/127.0.0.1:{port}"
    site = sites(port, "users", deployment / "site.auth")
    observer_line = (deployment / "site.auth").read_text().splitlines()[1]
    assert observer_line.startswith("observer:")
    unknown = tmp_path / "unknown.auth"
    unknown.write_text("mallory:" + observer_line.split(":")[1] + "\n")  # a known password
    with pytest.raises(LinkError, match=r"is user 'mallory' in site\.auth"):
        connect_master(site_ep, site_id="users", clock=WallClock(), auth_file=unknown, timeout_s=2)
    observer = tmp_path / "observer.auth"
    observer.write_text(observer_line + "\n")
    with connect_master(
        site_ep, site_id="users", clock=WallClock(), auth_file=observer, timeout_s=20.0
    ) as master:
        assert exchange(master, 1) == {0}
        stop(site)


# --------------------------------------------------------------------------- access control
def auth_file(deployment: Path, user: str, tmp_path: Path) -> Path:
    line = next(
        ln
        for ln in (deployment / "site.auth").read_text().splitlines()
        if ln.startswith(f"{user}:")
    )
    path = tmp_path / f"{user}.auth"
    path.write_text(line + "\n")
    return path


def send_for(ep: ZenohEndpoint, seqs: range, duration_s: float) -> list[Received]:
    """Send commands ``seqs`` (the last one "hold") every 50 ms for ``duration_s``; what came."""
    got: list[Received] = []
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        for seq in seqs:
            ep.send(command(seq, mode="hold" if seq == seqs[-1] else "move"))
        time.sleep(0.05)
        got += ep.receive()
    return got


@pytest.mark.slow  # a site in its own OS process
def test_acl_lets_only_the_commander_command_and_the_observer_only_watch(
    sites, deployment: Path, tmp_path: Path
) -> None:
    port = free_port()
    site_ep = f"tcp/127.0.0.1:{port}"
    site = sites(port, "acl", deployment / "site.auth", commanders="master", observers="observer")
    clock = WallClock()
    connect = {"site_id": "acl", "clock": clock, "timeout_s": 20.0}
    with (
        connect_master(
            site_ep, auth_file=auth_file(deployment, "observer", tmp_path), **connect
        ) as observer,
        connect_master(
            site_ep, auth_file=auth_file(deployment, "guest", tmp_path), **connect
        ) as guest,
    ):
        # Both are authenticated peers of the site, yet their commands (a "hold" among them,
        # which would end the site program) are denied at the site: no state echoes them.
        assert observer.peers() == guest.peers() == 1
        assert send_for(observer, range(100, 103), 1.5) == []
        assert send_for(guest, range(200, 203), 1.0) == []
        assert site.poll() is None  # the site did not act on either "hold"
        with connect_master(site_ep, auth_file=deployment / "master.auth", **connect) as master:
            assert exchange(master, 3) == {0, 1, 2}
            out = stop(site)
        watched = {
            r.message.executed_command_seq
            for r in observer.receive()
            if isinstance(r.message, SiteState)
        }
        assert guest.receive() == []  # the guest may not even watch
    # The site received exactly the commander's 3 commands and its "hold": nothing else.
    assert received(out) == ({0, 1, 2, 3}, 0)
    assert watched and watched <= {0, 1, 2, 3}  # the observer saw the commander's echoes


# --------------------------------------------------------------------------- TLS
@pytest.mark.slow  # a site in its own OS process
def test_over_tls_a_master_with_the_deployments_certificates_commands_and_another_cas_not(
    sites, deployment: Path, tmp_path: Path
) -> None:
    other = tmp_path / "other"
    write_deployment(other, now=dt.datetime.now(dt.UTC))
    # The impostor trusts the right CA (it would accept the site) but its certificate and
    # key are from another deployment, with the right password: only the CA is wrong.
    impostor = tmp_path / "impostor"
    impostor.mkdir()
    (impostor / "ca.pem").write_bytes((deployment / "ca.pem").read_bytes())
    for name in ("master.pem", "master.key"):
        (impostor / name).write_bytes((other / name).read_bytes())
    port = free_port()
    site = sites(port, "tls", deployment / "site.auth", tls_dir=deployment)
    connect = {"site_id": "tls", "clock": WallClock(), "auth_file": deployment / "master.auth"}
    with pytest.raises(LinkError) as info:
        connect_master(f"tls/localhost:{port}", tls_dir=impostor, timeout_s=3.0, **connect)
    assert f"that the certificates in {impostor} are from the site's CA" in str(info.value)
    # A tcp/ master cannot reach a tls/ listener at all.
    with pytest.raises(LinkError, match="not connected to the site"):
        connect_master(f"tcp/127.0.0.1:{port}", timeout_s=1.0, **connect)
    # The same site accepts the right certificate, by either name in its SANs; each
    # exchange ends with a "hold" that stops the site, so the second one gets a fresh site.
    for n, site_ep in enumerate((f"tls/localhost:{port}", f"tls/127.0.0.1:{port}")):
        if n:
            site = sites(port, "tls", deployment / "site.auth", tls_dir=deployment)
        with connect_master(site_ep, tls_dir=deployment, timeout_s=20.0, **connect) as master:
            assert exchange(master, 2) == {0, 1}
            out = stop(site)
        assert received(out) == ({0, 1, 2}, 0), (site_ep, out)
