"""Presence: liveliness tokens across sessions and processes; a killed site is noticed.

Every wait is bounded; the loss-detection times are measured by the link bench, and here
only held to a bound far above the issue's goal (1.5 s), so that a loaded machine passes.
"""

from __future__ import annotations

import datetime as dt
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from teletwin.clock import WallClock
from teletwin.errors import LinkError
from teletwin.link.keys import write_deployment
from teletwin.link.presence import Presence
from teletwin.link.zenoh_config import UserPassword, build_zenoh_config, open_zenoh_session
from teletwin.link.zenoh_link import SiteKeys

SRC = Path(__file__).resolve().parents[2] / "src"

# A site process that declares its token and watches the masters' until the file argv[3]
# exists (or 30 s), then prints what it saw.
SITE_PROGRAM = """
import sys, time
from pathlib import Path
from teletwin.clock import WallClock
from teletwin.link.presence import Presence
from teletwin.link.zenoh_session import listen_site

port, site_id, stop, auth, commanders, observers = sys.argv[1:7]
ep = listen_site([f"tcp/127.0.0.1:{port}"], site_id=site_id, clock=WallClock(),
                 allowed_users=Path(auth) if auth != "-" else None,
                 commanders=commanders.split(",") if commanders != "-" else None,
                 observers=observers.split(",") if observers != "-" else ())
presence = Presence(ep.session, ep.keys, role="site", clock=WallClock())
print("ready", flush=True)
deadline = time.monotonic() + 30.0
while not Path(stop).exists() and time.monotonic() < deadline:
    time.sleep(0.01)
# A master that saw this site may not be seen by it yet (the tokens cross both ways):
# give it up to 5 s more before reporting.
settle = time.monotonic() + 5.0
while not presence.state().present and time.monotonic() < settle:
    time.sleep(0.01)
st = presence.state()
print(f"present {','.join(k.rsplit('/', 1)[1] for k in st.present) or '-'} appeared {st.appeared}",
      flush=True)
presence.close()
ep.close()
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def sites():
    """``sites(port, site_id, stop_file, auth, commanders, observers)``; killed at the end."""
    started: list[subprocess.Popen[str]] = []

    def start(port: int, site_id: str, stop: Path, *roles: str) -> subprocess.Popen[str]:
        args = [str(port), site_id, str(stop), *(roles or ("-", "-", "-"))]
        proc = subprocess.Popen(
            [sys.executable, "-c", SITE_PROGRAM, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"},
        )
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=10)


def master_session(port: int, credentials: UserPassword | None = None):
    return open_zenoh_session(
        build_zenoh_config(connect=[f"tcp/127.0.0.1:{port}"], credentials=credentials)
    )


def test_each_side_sees_the_other_come_and_go() -> None:
    port = free_port()
    keys = SiteKeys("p1")
    clock = WallClock()
    with open_zenoh_session(build_zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])) as s_site:
        site = Presence(s_site, keys, role="site", clock=clock)
        m_session = master_session(port)
        master = Presence(m_session, keys, role="master", clock=clock, name="ann")
        st = master.wait(alive=True, timeout_s=20.0)
        assert st.present == (keys.alive_site,)
        st = site.wait(alive=True, timeout_s=20.0)
        assert st.present == (keys.alive_master("ann"),)
        m_session.close()
        st = site.wait(alive=False, timeout_s=10.0)
        assert (st.appeared, st.lost, st.present) == (1, 1, ())
        assert st.last_change_s is not None and st.last_change_s <= clock.now_s()
        with pytest.raises(LinkError, match=r"a master still absent after 0\.2 s"):
            site.wait(alive=True, timeout_s=0.2)
        site.close()


def test_another_master_cannot_fake_the_commanders_departure_with_a_token_of_its_name() -> None:
    # The site frees its commander when the token alive/master/<name> goes. A second master
    # may declare tokens on alive/master/* (the ACL allows it); declaring one under the
    # commander's name and withdrawing it must not make the commander look gone: Zenoh
    # withdraws a key only when its last token goes.
    port = free_port()
    keys = SiteKeys("p2")
    clock = WallClock()
    with open_zenoh_session(build_zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])) as s_site:
        site = Presence(s_site, keys, role="site", clock=clock)
        ann_session, bo_session = master_session(port), master_session(port)
        Presence(ann_session, keys, role="master", clock=clock, name="ann")
        Presence(bo_session, keys, role="master", clock=clock, name="ann")  # the fake
        Presence(bo_session, keys, role="master", clock=clock, name="bo")
        ann, bo = keys.alive_master("ann"), keys.alive_master("bo")
        deadline = time.monotonic() + 20.0
        while site.state().present != (ann, bo) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert site.state().present == (ann, bo)
        bo_session.close()  # both of bo's tokens go together
        deadline = time.monotonic() + 10.0
        while bo in site.state().present and time.monotonic() < deadline:
            time.sleep(0.01)
        st = site.state()
        assert st.present == (ann,) and st.lost == 1
        ann_session.close()
        st = site.wait(alive=False, timeout_s=10.0)
        assert st.lost == 2
        site.close()


@pytest.mark.slow  # a site in its own OS process
def test_a_killed_site_is_lost_and_a_restarted_one_found_again(sites, tmp_path: Path) -> None:
    port = free_port()
    keys = SiteKeys("p2")
    clock = WallClock()
    site = sites(port, "p2", tmp_path / "stop")
    with master_session(port) as session:
        master = Presence(session, keys, role="master", clock=clock)
        master.wait(alive=True, timeout_s=20.0)
        site.send_signal(signal.SIGKILL)
        t_kill_s = clock.now_s()
        st = master.wait(alive=False, timeout_s=10.0)
        assert st.last_change_s is not None
        # The kernel closes a killed process's socket, so Zenoh notices at once; the lease
        # (1 s) bounds it when the machine vanishes instead. 5 s: far above, never flaky.
        assert st.last_change_s - t_kill_s < 5.0
        site.communicate(timeout=10)
        again = sites(port, "p2", tmp_path / "stop")  # same endpoint: the master reconnects
        st = master.wait(alive=True, timeout_s=20.0)
        assert (st.appeared, st.lost) == (2, 1)
        (tmp_path / "stop").write_text("")
        out, _ = again.communicate(timeout=20)
        assert out.splitlines()[-1] == "present master appeared 1"
        master.close()


@pytest.mark.slow  # a site in its own OS process
def test_with_access_control_masters_and_observers_see_the_site_and_are_seen(
    sites, tmp_path: Path
) -> None:
    d = tmp_path / "deploy"
    write_deployment(d, now=dt.datetime.now(dt.UTC), users=("boss", "watcher", "guest"))
    lines = {ln.split(":")[0]: ln.split(":")[1] for ln in (d / "site.auth").read_text().split()}
    port = free_port()
    keys = SiteKeys("p3")
    clock = WallClock()
    stop = tmp_path / "stop"
    site = sites(port, "p3", stop, str(d / "site.auth"), "boss", "watcher")
    views = {}
    sessions = []
    try:
        for user in ("boss", "watcher", "guest"):
            sessions.append(master_session(port, UserPassword(user, lines[user])))
            views[user] = Presence(sessions[-1], keys, role="master", clock=clock, name=user)
        assert views["boss"].wait(alive=True, timeout_s=20.0).present == (keys.alive_site,)
        assert views["watcher"].wait(alive=True, timeout_s=20.0).alive
        # The guest is an authenticated peer, but access control shows it nothing.
        assert len(sessions[2].info.peers_zid()) == 1
        with pytest.raises(LinkError, match="the site still absent"):
            views["guest"].wait(alive=True, timeout_s=1.5)
        stop.write_text("")
        out, _ = site.communicate(timeout=20)
    finally:
        for session in sessions:
            session.close()
    assert out.splitlines()[-1] == "present boss,watcher appeared 2"


@pytest.mark.slow  # a site in its own OS process, and Zenoh's 10 s close timeout
def test_closing_a_master_whose_site_froze_does_not_raise(sites, tmp_path: Path) -> None:
    from teletwin.link.zenoh_session import connect_master

    port = free_port()
    site = sites(port, "fz", tmp_path / "stop")
    clock = WallClock()
    master = connect_master(f"tcp/127.0.0.1:{port}", site_id="fz", clock=clock, timeout_s=20.0)
    presence = Presence(master.session, master.keys, role="master", clock=clock)
    try:
        presence.wait(alive=True, timeout_s=20.0)
        site.send_signal(signal.SIGSTOP)  # frozen, not killed: its socket stays open
        presence.wait(alive=False, timeout_s=10.0)  # the lease (1 s) tells
    finally:
        presence.close()
        master.close()  # Zenoh's close times out (a ZError) after 10 s: logged, not raised
        site.send_signal(signal.SIGCONT)
