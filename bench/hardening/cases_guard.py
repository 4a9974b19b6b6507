"""Attacks on the site's guards, the watchdog and the master's clock handling (issue 10 §1).

Scenarios, each run in a worker process on the tree under test (``TELETWIN_ATTACK_SRC``):

- lockout: one implausible command (seq 2**63-1, t_s 10**6 s ahead, both; first or after
  valid ones) to a ``CommandGuard``, then 100 valid commands at 100 Hz: clean if the bad
  one is dropped and the 100 accepted, silent-wrong if the guard locks out;
- the same through a real ``SiteServer`` + ``SimSite``, and a command the *site's* guard
  rejects (far outside the workspace) with a plausible seq jump of 100;
- the watchdog under 2 s of commands the site's guard rejects (must trip once), and 2 s
  of silence (the control);
- plausible traffic that must still pass (a lossy 1 kHz stream, a gap of 50 seqs);
- ``check_command`` on 26 malformed ``ArmCommand`` s (one wrong type or value in each
  field): clean if rejected, traceback if it raises, silent-wrong if accepted; and two
  well-formed ones (ok if accepted);
- the master receiving states from a site clock ahead of (or far behind) its own.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from bench.hardening.cases_link import attack_src, run_worker, to_outcome
from bench.hardening.harness import Case

__all__ = ["cases"]

Result = tuple[str, str]


# --------------------------------------------------------------------------- link guard
def _cmd(seq: int, t_s: float, *, ttl_s: float = 1.0, p: Any = (0.45, 0.0, 0.65)) -> Any:
    from teletwin.geometry import SE3
    from teletwin.link.messages import Command

    return Command(
        seq=seq,
        t_s=t_s,
        expires_s=t_s + ttl_s,
        T_world_ee_target=SE3.from_translation(list(p)),
        gripper_target_m=0.05,
    )


def _follow(guard: Any, first_seq: int, t0_s: float, n: int = 100) -> int:
    ok = 0
    for k in range(n):
        t = t0_s + 0.01 * k
        ok += guard.accept(_cmd(first_seq + k, t), t) is None
    return ok


def _lockout(bad_seq: int | None, bad_lead_s: float, *, first: bool) -> Callable[[], Result]:
    def run() -> Result:
        from teletwin.link.guard import CommandGuard

        guard = CommandGuard(watchdog_s=0.5)
        seq0 = 0 if first else _follow(guard, 0, 0.0, 5)
        t = 0.05
        seq = bad_seq if bad_seq is not None else seq0
        reason = guard.accept(_cmd(seq, t + bad_lead_s, ttl_s=1e6), t)
        n = _follow(guard, seq0, t + 0.01)
        if n < 100:
            return "silent_wrong", f"{n} of 100 later commands accepted (bad one: {reason})"
        return ("clean" if reason else "silent_wrong"), f"dropped as {reason}"

    return run


def _plausible(period_s: float, seq_step: int) -> Callable[[], Result]:
    def run() -> Result:
        from teletwin.link.guard import CommandGuard

        guard = CommandGuard(watchdog_s=0.5)
        n = sum(
            guard.accept(_cmd(k * seq_step, k * period_s), k * period_s + 0.02) is None
            for k in range(100)
        )
        return ("ok" if n == 100 else "silent_wrong"), f"{n} of 100 accepted"

    return run


# --------------------------------------------------------------------------- the site
def _session() -> Any:
    from teletwin.missions import Session, SessionConfig
    from teletwin.scene import load_world

    return Session(load_world("smoke-lever"), seed=0, config=SessionConfig(delay_s=0.05))


def _site_cmd(s: Any, seq: int, p: Any, *, lead_s: float = 0.0) -> Any:
    from teletwin.link.messages import Command
    from teletwin.scene.tcp import tcp_pose

    now = s.now_s + lead_s
    T = tcp_pose(s.world.scene.robot, np.asarray(p, dtype=np.float64), math.pi / 2)
    return Command(seq=seq, t_s=now, expires_s=now + 1.0, T_world_ee_target=T,
                   gripper_target_m=0.05)  # fmt: skip


def _site_stream(s: Any, first_seq: int, n: int, p: Any) -> int:
    before = s.server.guard.stats().accepted
    for k in range(n):
        s.link.master.send(_site_cmd(s, first_seq + k, p))
        s.run_for(0.01)
    s.run_for(0.1)
    return s.server.guard.stats().accepted - before


FAR_P = (5.0, 0.0, 0.6)
NAN, INF = float("nan"), float("inf")


def _site_lockout(bad_seq: int | None, lead_s: float, p: Any) -> Callable[[], Result]:
    def run() -> Result:
        s = _session()
        home = s.world.scene.robot.home_tcp_world()
        _site_stream(s, 0, 5, home)
        s.link.master.send(_site_cmd(s, 104 if bad_seq is None else bad_seq, p, lead_s=lead_s))
        s.run_for(0.1)
        n = _site_stream(s, 5, 100, home)
        return ("clean" if n == 100 else "silent_wrong"), f"{n} of 100 later commands accepted"

    return run


def _watchdog(p: Any | None) -> Callable[[], Result]:
    def run() -> Result:
        s = _session()
        home = s.world.scene.robot.home_tcp_world()
        _site_stream(s, 0, 1, home)
        if p is None:
            s.run_for(2.0)
        else:
            _site_stream(s, 1, 200, p)
        trips = s.server.guard.stats().watchdog_trips
        good = trips == 1 and s.server.state().holding
        return ("ok" if good else "silent_wrong"), f"{trips} watchdog trips in 2 s"

    return run


def _sim_site_lockout(stamp_s: float, p: Any) -> Callable[[], Result]:
    def run() -> Result:
        from teletwin.sim import ArmCommand, SimSite

        s = _session()  # only for its clock and site: SimSite.apply is called directly
        site: SimSite = s.site
        good = (0.45, 0.0, 0.65)
        bad = site.apply(ArmCommand(stamp_s=stamp_s, p_world=p))
        n = sum(site.apply(ArmCommand(stamp_s=0.01 * k, p_world=good)).accepted for k in range(100))
        if n < 100:
            return "silent_wrong", f"{n} of 100 later commands accepted"
        return ("silent_wrong" if bad.accepted else "clean"), bad.reason

    return run


# --------------------------------------------------------------------------- check_command
MALFORMED: list[tuple[str, dict[str, Any]]] = [
    ("stamp_s None", {"stamp_s": None}),
    ("stamp_s '0.0'", {"stamp_s": "0.0"}),
    ("stamp_s list", {"stamp_s": [0.0, 1.0]}),
    ("stamp_s array", {"stamp_s": np.array([0.0, 1.0])}),
    ("stamp_s True", {"stamp_s": True}),
    ("expires_s None", {"expires_s": None}),
    ("expires_s 'never'", {"expires_s": "never"}),
    ("expires_s nan", {"expires_s": NAN}),
    ("expires_s [inf]", {"expires_s": [INF]}),
    ("pitch_rad None", {"pitch_rad": None}),
    ("pitch_rad 'down'", {"pitch_rad": "down"}),
    ("pitch_rad array", {"pitch_rad": np.array([1.0, 2.0])}),
    ("pitch_rad 10**400", {"pitch_rad": 10**400}),
    ("p_world None", {"p_world": None}),
    ("p_world bools", {"p_world": [True, False, True]}),
    ("p_world dict", {"p_world": {"x": 0.5}}),
    ("p_world inf", {"p_world": [0.5, 0.0, INF]}),
    ("p_world 10**400", {"p_world": [10**400, 0.0, 0.45]}),
    ("gripper 'open'", {"gripper": "open"}),
    ("gripper mode 'grip'", {"gripper": ("grip", 0.05, 10.0)}),
    ("gripper opening None", {"gripper": ("position", None, 10.0)}),
    ("gripper force 'hard'", {"gripper": ("position", 0.05, "hard")}),
    ("gripper mode list", {"gripper": (["position"], 0.05, 10.0)}),
    ("gains 'stiff'", {"gains": "stiff"}),
    ("hold 'false'", {"hold": "false"}),
    ("hold None", {"hold": None}),
]
WELL_FORMED: list[tuple[str, dict[str, Any]]] = [
    ("well-formed target", {}),
    ("well-formed numpy hold", {"stamp_s": np.float64(1.0), "hold": np.bool_(True)}),
]


def _check(fields: dict[str, Any], *, expect_accept: bool) -> Callable[[], Result]:
    def run() -> Result:
        from teletwin.scene import load_world
        from teletwin.sim import ArmCommand, GripperCommand
        from teletwin.sim.guard import GuardLimits, Workspace, check_command

        spec = load_world("smoke-lever").scene.robot
        f = {"stamp_s": 0.0, "p_world": (0.5, 0.0, 0.45), **fields}
        if isinstance(f.get("gripper"), tuple):
            f["gripper"] = GripperCommand(*f["gripper"])
        verdict = check_command(
            ArmCommand(**f), spec, Workspace.from_robot(spec), GuardLimits(),
            now_s=0.0, last_stamp_s=-math.inf,
        )  # fmt: skip
        if expect_accept:
            return ("ok" if verdict.accepted else "silent_wrong"), verdict.reason
        return ("silent_wrong" if verdict.accepted else "clean"), verdict.reason

    return run


# --------------------------------------------------------------------------- the master
def _master_clock(ahead_s: float) -> Callable[[], Result]:
    def run() -> Result:
        from teletwin.geometry import SE3
        from teletwin.link.messages import SiteState

        s = _session()
        s.station.command(s.world.scene.robot.home_tcp_world(), math.pi / 2, gripper_m=0.05)
        s.run_for(0.2)
        for k in range(10):
            s.link.site.send(
                SiteState(
                    seq=10**6 + k, t_s=max(0.0, s.now_s + ahead_s), q_rad=np.zeros(4),
                    qd_rad_per_s=np.zeros(4), T_world_ee=SE3.from_translation([0.45, 0, 0.65]),
                    gripper_opening_m=0.05, finger_force_n=np.zeros(2),
                    wrist_wrench_n_nm=np.zeros(6),
                )
            )  # fmt: skip
            s.run_for(0.01)
        s.run_for(0.3)
        st = s.station.state
        lives = st is not None and st.seq < 10**6 and st.t_s > s.now_s - 0.2
        return ("clean" if lives else "silent_wrong"), "the master loop lived"

    return run


SCENARIOS: dict[str, Callable[[], Result]] = {
    "lockout: seq 2**63-1 after 5 valid": _lockout(2**63 - 1, 0.0, first=False),
    "lockout: t_s 1e6 s ahead after 5 valid": _lockout(None, 1e6, first=False),
    "lockout: seq 2**63-1 and t_s 1e6 s ahead": _lockout(2**63 - 1, 1e6, first=False),
    "lockout: seq 2**63-1 as the first command": _lockout(2**63 - 1, 0.0, first=True),
    "lockout: t_s 1e6 s ahead as the first command": _lockout(None, 1e6, first=True),
    "plausible: lossy 1 kHz stream (every 2nd lost)": _plausible(0.002, 2),
    "plausible: gaps of 50 seqs at 10 Hz": _plausible(0.1, 50),
    "site lockout: far target the site rejects, seq +100": _site_lockout(None, 0.0, FAR_P),
    "site lockout: seq 2**63-1": _site_lockout(2**63 - 1, 0.0, (0.45, 0.0, 0.65)),
    "site lockout: t_s 1e6 s ahead": _site_lockout(5, 1e6, (0.45, 0.0, 0.65)),
    "site guard: stamp 1e6 s ahead, then 100 valid": _sim_site_lockout(1e6, (0.45, 0.0, 0.65)),
    "site guard: NaN target stamped 1e6 s ahead": _sim_site_lockout(1e6, (NAN, 0.0, 0.65)),
    "watchdog: 2 s of commands the site rejects": _watchdog(FAR_P),
    "watchdog: 2 s of silence": _watchdog(None),
    **{f"check_command: {n}": _check(f, expect_accept=False) for n, f in MALFORMED},
    **{f"check_command: {n}": _check(f, expect_accept=True) for n, f in WELL_FORMED},
    "master: states from a site clock 1 s ahead": _master_clock(1.0),
    "master: states from a site clock far behind": _master_clock(-1e9),
}


def _worker() -> None:
    results: dict[str, Result] = {}
    for name, run in SCENARIOS.items():
        try:
            results[name] = run()
        except Exception as exc:  # the defect measured: a scenario that raised
            results[name] = ("traceback", f"{type(exc).__name__}: {exc}"[:200])
    print(json.dumps(results))


@cache
def _results(src: str, tmp: str) -> dict[str, Result]:
    return run_worker("bench.hardening.cases_guard", src, tmp)


def cases(tmp: Path) -> list[Case]:
    return [
        Case(name=n, call=lambda n=n: to_outcome(_results(attack_src(), str(tmp)), n))
        for n in SCENARIOS
    ]
