"""Shared fixtures of the console tests."""

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest


def _wait_until(cond: Callable[[], bool], timeout_s: float) -> bool:
    """Poll ``cond`` every 10 ms until it holds or ``timeout_s`` passes; its last value."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


@pytest.fixture
def wait_until() -> Callable[[Callable[[], bool], float], bool]:
    """``wait_until(cond, timeout_s)``: for state another thread or process changes."""
    return _wait_until


class ServedSite:
    """A ``teletwin site serve WORLD`` child process on 127.0.0.1; ready once it printed
    ``site ready on ENDPOINT`` (at most 90 s)."""

    def __init__(self, world: str, port: int, site_id: str = "t") -> None:
        src = Path(__file__).resolve().parents[2] / "src"
        gl = os.environ.get("MUJOCO_GL", "egl")
        env = {**os.environ, "PYTHONPATH": str(src), "MUJOCO_GL": gl}
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.port = port
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "teletwin.cli.main", "site", "serve", world,
             "--listen", self.endpoint, "--site-id", site_id, "--no-record"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env,
        )  # fmt: skip
        self.lines: list[str] = []
        ready = threading.Event()

        def read() -> None:
            assert self.proc.stdout is not None
            for line in self.proc.stdout:
                self.lines.append(line.rstrip("\n"))
                ready.set()

        threading.Thread(target=read, daemon=True).start()
        if not ready.wait(90.0):
            self.kill()
            raise AssertionError(f"the site did not print its ready line in 90 s: {self.lines}")
        assert self.lines[0] == f"site ready on {self.endpoint}"

    def kill(self) -> None:
        """kill -9, and wait (at most 10 s) until it is gone."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def served_site() -> Iterator[Callable[..., ServedSite]]:
    """``served_site(world, port=None)`` starts a site process; every one is killed after."""
    started: list[ServedSite] = []

    def start(world: str, port: int | None = None) -> ServedSite:
        site = ServedSite(world, free_port() if port is None else port)
        started.append(site)
        return site

    yield start
    for site in started:
        site.kill()


@pytest.fixture(scope="session")
def lever_calibration():
    """A trusted calibration of the smoke-lever's lever (position and yaw) from simulated
    clicks in both cameras, and those clicks: (CalibrationResult, list of Correspondence)."""
    from teletwin.calibrate import calibrate, simulate_clicks
    from teletwin.scene import load_world

    w = load_world("smoke-lever")
    corr = simulate_clicks(
        w.true_scene(),
        cameras=["left", "right"],
        features="lever.*",
        sigma_px=0.5,
        click_sigma_px=0.5,
        rng=np.random.default_rng(0),
    )
    pose = ("lever.position.x", "lever.position.y", "lever.position.z", "lever.yaw")
    result = calibrate(w.scene, corr.points, pose, rng=np.random.default_rng(0))
    assert result.trusted
    return result, list(corr.points)
