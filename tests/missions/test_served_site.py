"""Master and site as two OS processes over Zenoh on 127.0.0.1 (issue 11).

The site is ``teletwin site serve`` in a child process; masters are
:class:`~teletwin.missions.RemoteSession` s in this process (or in a second child, for the
master that is killed). Every wait is bounded. Times that depend on the machine (detection
of a loss, the hold after it) are held to bounds far above the issue's goals, which the link
bench measures; what is asserted exactly is what must never happen: a command of the wrong
master, or of a site's former life, moving the arm.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from teletwin.errors import LinkError
from teletwin.link import LinkConfig
from teletwin.missions import RemoteSession, RemoteSite, SessionConfig
from teletwin.scene import load_world

pytestmark = pytest.mark.slow  # a MuJoCo site in its own process, real time

SRC = Path(__file__).resolve().parents[2] / "src"
ENV = {**os.environ, "PYTHONPATH": str(SRC), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Site:
    """A ``teletwin site serve`` child process; ``ready`` once it printed its line."""

    def __init__(self, world: str, port: int, *extra: str) -> None:
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "teletwin.cli.main", "site", "serve", world,
             "--listen", self.endpoint, "--site-id", "t", "--no-record", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
        )  # fmt: skip
        self.lines: list[str] = []
        self._ready = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        if not self._ready.wait(60.0):
            self.kill()
            raise AssertionError(f"site not ready in 60 s: {self.lines} {self.stderr()}")
        assert self.lines[0] == f"site ready on {self.endpoint}"

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            self._ready.set()

    def stderr(self) -> str:
        if self.proc.poll() is None:
            return ""
        assert self.proc.stderr is not None
        return self.proc.stderr.read()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)


@pytest.fixture
def sites() -> Iterator[list[Site]]:
    started: list[Site] = []
    yield started
    for s in started:
        s.kill()


def _master(endpoint: str, name: str, note=None, **kw) -> RemoteSession:
    site = RemoteSite(endpoint, site_id="t", name=name, connect_timeout_s=30.0, **kw)
    return RemoteSession(
        load_world("smoke-lever"), site, seed=0, config=SessionConfig(delay_s=0.1), note=note
    )


def _drive(masters: list[RemoteSession], seconds: float, *, to=None, by=None) -> None:
    """Step every master for ``seconds``; ``by`` commands ``to`` at 100 Hz."""
    end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < end:
        for m in masters:
            m.step()
        if by is not None and k % 10 == 0:
            by.station.command(to, np.pi / 2, gripper_m=0.05)
        k += 1


def _tcp(m: RemoteSession) -> np.ndarray:
    assert m.truth.tcp_m, "no ground truth arrived"
    return m.truth.tcp_m[-1]


def test_one_master_commands_the_other_observes_until_control_is_handed_over(sites) -> None:
    sites.append(site := Site("smoke-lever", free_port()))
    said_ann: list[str] = []
    said_bo: list[str] = []
    ann = _master(site.endpoint, "ann", note=said_ann.append)
    bo = _master(site.endpoint, "bo", note=said_bo.append)
    try:
        ann.start()
        assert ann.station.commanding
        # What the operator reads while it connects (a remote demo was silent for seconds).
        assert said_ann == [
            f"connecting to the site at {site.endpoint} (waiting up to 30 s)",
            "connected: asking the site for control",
            "commanding the site; comparing the two clocks",
        ]
        with pytest.raises(LinkError, match="commanded by 'ann'"):
            bo.start()  # it may not take control from a live commander ...
        bo.start(take_control=False)  # ... it observes
        assert said_bo[-1] == "connected: observing the site"
        assert bo.station.control is not None and bo.station.control.commander is not None
        assert bo.station.control.commander.name == "ann" and not bo.station.commanding
        home = ann.world.scene.robot.home_tcp_world()
        p_ann, p_bo = home + np.array([0.0, 0.06, 0.0]), home + np.array([0.0, -0.06, 0.0])
        _drive([ann, bo], 2.0, to=p_ann, by=ann)
        for _ in range(5):
            assert bo.station.command(p_bo, np.pi / 2, gripper_m=0.05) is None
        assert bo.station.withheld["observer"] == 5
        _drive([ann, bo], 0.5, to=p_ann, by=ann)
        assert np.linalg.norm(_tcp(bo) - p_ann) < 0.005  # the observer sees the truth too
        assert bo.station.state is not None  # and the site's state, without clock sync
        # Hand-over: ann releases, bo asks and commands; ann is now the one withheld.
        ann.station.release_control()
        _drive([ann, bo], 0.5)
        assert bo.station.control.commander is None
        assert bo.station.request_control("bo")
        deadline = time.monotonic() + 10.0
        while not bo.station.commanding and time.monotonic() < deadline:
            _drive([ann, bo], 0.05)
        assert bo.station.commanding and not ann.station.commanding
        _drive([ann, bo], 3.0, to=p_bo, by=bo)
        assert ann.station.command(p_ann, np.pi / 2, gripper_m=0.05) is None
        assert np.linalg.norm(_tcp(bo) - p_bo) < 0.005
    finally:
        ann.close()
        bo.close()


def test_a_killed_site_is_lost_the_master_stops_and_rejoins_a_restarted_one(sites) -> None:
    port = free_port()
    sites.append(site := Site("smoke-lever", port))
    m = _master(site.endpoint, "ann")
    try:
        m.start()
        home = m.world.scene.robot.home_tcp_world()
        p_old = home + np.array([0.0, 0.08, 0.0])
        _drive([m], 1.0, to=p_old, by=m)  # mid-motion
        old_session = m.station.session_id
        old_cmd = m.station.last_command
        assert old_cmd is not None
        site.kill()
        t_kill = time.monotonic()
        while not m.site_lost and time.monotonic() < t_kill + 10.0:
            m.step()
        assert m.site_lost
        # The kernel closes the killed process's socket: Zenoh sees it at once (the bench
        # measures it over 20 kills); 5 s is far above, for a loaded machine.
        assert time.monotonic() - t_kill < 5.0
        for _ in range(3):
            assert m.station.command(p_old, np.pi / 2, gripper_m=0.05) is None
        assert m.station.withheld["suspended"] >= 3
        sites.append(Site("smoke-lever", port))  # the same endpoint: the master reconnects
        deadline = time.monotonic() + 30.0
        while not m.station.commanding and time.monotonic() < deadline:
            m.step()
        assert m.station.commanding and m.station.session_id != old_session
        _drive([m], 1.5)
        # The twin's robot follows the new site's state: its arm starts at home again.
        assert m.station.state is not None
        assert np.linalg.norm(m.station.state.T_world_ee.translation() - home) < 0.01
        # Commands of the old session reach the new site (as if queued before the loss):
        # none runs, whatever its seq and stamps.
        for k in range(20):
            t = m.now_s
            m.zenoh.send(replace(old_cmd, seq=old_cmd.seq + 1 + k, t_s=t, expires_s=t + 5.0))
            _drive([m], 0.01)
        _drive([m], 1.5)
        assert np.linalg.norm(_tcp(m) - home) < 0.002
        assert m.site_info.get("rejected.not_commander", 0) >= 20
    finally:
        m.close()


MASTER_PROGRAM = """
import sys, numpy as np
from teletwin.missions import RemoteSession, RemoteSite, SessionConfig
from teletwin.scene import load_world
m = RemoteSession(load_world("smoke-lever"), RemoteSite(sys.argv[1], site_id="t", name="ann",
                  connect_timeout_s=30.0), seed=0, config=SessionConfig(delay_s=0.1))
m.start()
home = m.world.scene.robot.home_tcp_world()
print("moving", flush=True)
k = 0
while True:  # a slow circle, 100 Hz commands, until killed
    t = m.now_s
    p = home + 0.05 * np.array([0.0, np.sin(0.8 * t), np.cos(0.8 * t) - 1.0])
    if k % 10 == 0:
        m.station.command(p, np.pi / 2, gripper_m=0.05)
    m.step()
    k += 1
"""


def test_a_killed_master_leaves_the_arm_held_where_it_was(sites) -> None:
    sites.append(site := Site("smoke-lever", free_port()))
    master = subprocess.Popen(
        [sys.executable, "-c", MASTER_PROGRAM, site.endpoint],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    watcher = _master(site.endpoint, "obs")
    try:
        assert master.stdout is not None
        line = master.stdout.readline()  # bounded: the program itself waits at most 30 s
        assert line.strip() == "moving", master.stderr.read() if master.stderr else ""
        watcher.start(take_control=False)
        _drive([watcher], 2.0)  # the arm moves
        moving = np.array(watcher.truth.tcp_m[-100:])
        assert np.ptp(moving, axis=0).max() > 0.005
        master.send_signal(signal.SIGKILL)
        master.wait(timeout=10)
        t_kill = time.monotonic()
        held_at = None
        while time.monotonic() < t_kill + 5.0:
            watcher.step()
            st = watcher.station.state
            if held_at is None and st is not None and st.holding:
                held_at = time.monotonic()
        # Held on the master's token withdrawal (at once) or by the watchdog (0.5 s); 3 s
        # is far above both, for a loaded machine. The bench measures it over 20 kills.
        assert held_at is not None and held_at - t_kill < 3.0
        t = np.asarray(watcher.truth.t_s)
        tcp = np.asarray(watcher.truth.tcp_m)
        after = tcp[t >= t[-1] - 1.5]  # the last 1.5 s, all after the hold
        assert np.linalg.norm(after - after[0], axis=1).max() < 0.001
    finally:
        if master.poll() is None:
            master.kill()
        master.communicate(timeout=10)
        watcher.close()


@pytest.mark.parametrize("offset_s", [5.0, -5.0])
def test_clocks_five_seconds_apart_are_estimated_and_commands_flow(sites, offset_s) -> None:
    sites.append(site := Site("smoke-lever", free_port(), "--clock-offset", str(offset_s)))
    m = _master(site.endpoint, "ann", emulate=LinkConfig(delay_s=0.2, allow_reorder=False))
    try:
        m.start()
        home = m.world.scene.robot.home_tcp_world()
        target = home + np.array([0.0, 0.05, 0.0])
        _drive([m], 3.0, to=target, by=m)
        assert np.linalg.norm(_tcp(m) - target) < 0.005
        # The one-way delay shown is the emulated 0.2 s (plus loopback and the 1 ms loops),
        # not the clocks' 5 s apart, and the master dropped no state.
        assert m.station.tau_s is not None and 0.19 < m.station.tau_s < 0.3
        assert m.station.dropped.get("site_clock_ahead", 0) == 0
        last = m.station.last_command
        assert last is not None
        _drive([m], 2.5)  # no more commands; the site's counters (1 Hz) catch up
        # Every command reached the site and none was taken for expired or from the future
        # (the site compares their stamps with its estimate of the master's clock).
        dropped = {k: v for k, v in m.site_info.items() if k.startswith("dropped.") and v}
        # (the site also refuses the time echo this master may send before it hears that
        # it commands: no command, not counted here)
        rejected = sum(
            v
            for k, v in m.site_info.items()
            if k.startswith("rejected.") and k != "rejected.echo_not_from_commander"
        )
        assert dropped == {}
        assert m.site_info["commands_accepted"] + rejected == last.seq + 1
        assert rejected <= 2
    finally:
        m.close()


@pytest.mark.parametrize("mission", ["smoke-lever", "space-ball"])
def test_the_mission_succeeds_across_two_processes(sites, tmp_path: Path, mission) -> None:
    sites.append(site := Site(mission, free_port(), "--seed", "1"))
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "teletwin.cli.main", "demo", "--mission", mission, "--seed", "1",
         "--site", site.endpoint, "--site-id", "t", "--out", str(out), "--json"],
        capture_output=True, text=True, env=ENV, timeout=300,
    )  # fmt: skip
    m = json.loads((out / "metrics.json").read_text())[mission]
    keys = ("lever_angle_deg", "fan_on", "peak_contact_force_n", "ball_lift_mm", "ball_held_s",
            "failure", "link")  # fmt: skip
    assert proc.returncode == 0, {k: m.get(k) for k in keys}
    assert m["success"] is True
    assert m["link"]["transport"] == "zenoh"
    assert m["delay_s"] == {"smoke-lever": 0.1, "space-ball": 3.0}[mission]


def test_only_a_judge_reads_the_ground_truth_and_an_observer_cannot_ask_for_control(
    sites, tmp_path: Path
) -> None:
    import datetime as dt

    from teletwin.link import write_deployment

    write_deployment(tmp_path, now=dt.datetime.now(dt.UTC), users=("master", "observer"))
    lines = dict(ln.split(":", 1) for ln in (tmp_path / "site.auth").read_text().splitlines())
    (tmp_path / "observer.auth").write_text(f"observer:{lines['observer']}\n")
    roles = ["--commanders", "master", "--observers", "observer", "--judges", "master"]
    auth = ["--auth", str(tmp_path / "site.auth")]
    sites.append(site := Site("smoke-lever", free_port(), *auth, *roles))
    judge = _master(site.endpoint, "master", auth_file=tmp_path / "master.auth")
    watcher = _master(site.endpoint, "observer", auth_file=tmp_path / "observer.auth")
    try:
        judge.start()
        watcher.start(take_control=False)  # it sees the site's state and who commands
        assert watcher.station.state is not None
        watcher.station.release_control()  # a request the ACL denies: nothing happens
        judge.station.release_control()
        _drive([judge, watcher], 1.0)
        assert watcher.station.request_control("observer")
        _drive([judge, watcher], 2.0)
        assert judge.truth.t_s and judge.site_info  # the judge reads the ground truth
        assert watcher.truth.t_s == [] and watcher.site_info == {}  # the observer does not
        # Nobody commands: the observer's request was denied by access control at the site.
        assert watcher.station.control is not None and watcher.station.control.commander is None
        assert judge.site_info.get("rejected.no_arbitration", 0) == 0
    finally:
        judge.close()
        watcher.close()
