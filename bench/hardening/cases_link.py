"""Attacks on the link decoder and on the loops behind it (issue 10 §1).

Inputs are built here from msgpack and struct alone (hand-written wire maps of every message
kind, and the fixed layout of commands and states, so they do not depend on the tree under
test), seeded and deterministic:

- byte mutations (flips, inserts, deletes, truncations, appends) of a valid encoding of
  every message kind;
- random msgpack structures, and maps with a valid ``kind`` but random fields;
- a wrong value in every field of every kind (wrong type, NaN/inf, out of range);
- array triples with hostile dtypes and shapes (element counts that overflow int64);
- the fixed layout (issue 11): valid commands and states, their byte mutations, a NaN or
  inf in every double, wrong values, versions, modes, flags, task states and sizes;
- two loop cases: the site and the master receiving a shape-overflow message.

Each input is decoded by :func:`teletwin.link.codec.decode` and by a ``Decoder`` in a worker
process run on the source tree under test (``TELETWIN_ATTACK_SRC``, set by the harness):
a ``TeletwinError`` is a clean error, a returned message is ok if every number in it is
finite (else silent-wrong) and silent-wrong if the input was one the decoder must refuse,
any other exception (or a ``Decoder`` that raises) is a traceback.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from bench.hardening.harness import Case, Outcome

__all__ = ["cases"]

ROOT = Path(__file__).resolve().parents[2]
SEED = 20261215
N_MUTATIONS_PER_KIND = 400
N_RANDOM_STRUCTURES = 400
WORKER_TIMEOUT_S = 600.0

Input = tuple[str, bytes, str]  # (name, data, expect: "any" or "error")


# --------------------------------------------------------------------------- wire maps
def _arr(dtype: str, shape: list[int], values: np.ndarray) -> list[Any]:
    return [dtype, shape, np.ascontiguousarray(values, dtype=np.dtype(dtype)).tobytes()]


def _valid_wires() -> dict[str, dict[str, Any]]:
    pose = [1.0, 0.0, 0.0, 0.0, 0.45, 0.0, 0.6]
    return {
        "command": {
            "kind": "command",
            "version": 1,
            "seq": 3,
            "t_s": 1.0,
            "expires_s": 2.0,
            "T_world_ee_target": pose,
            "gripper_target_m": 0.02,
            "gripper_force_n": 10.0,
            "mode": "move",
        },
        # Command v2 (issue 11) carries the master's session; v1 is what the tree before it
        # took. Each tree refuses the other's version, and is attacked through its own.
        "command_v2": {
            "kind": "command",
            "version": 2,
            "seq": 3,
            "t_s": 1.0,
            "expires_s": 2.0,
            "T_world_ee_target": pose,
            "gripper_target_m": 0.02,
            "gripper_force_n": 10.0,
            "mode": "move",
            "session_id": 7,
        },
        "site_state": {
            "kind": "site_state",
            "version": 1,
            "seq": 7,
            "t_s": 0.5,
            "q_rad": _arr("<f8", [4], np.array([0.1, 0.2, 0.3, 0.4])),
            "qd_rad_per_s": _arr("<f8", [4], np.zeros(4)),
            "T_world_ee": pose,
            "gripper_opening_m": 0.04,
            "finger_force_n": _arr("<f8", [2], np.array([1.0, 1.5])),
            "wrist_wrench_n_nm": _arr("<f8", [6], np.arange(6.0)),
            "task_state": {"lever.angle_rad": 0.1, "fan.on": False},
            "executed_command_seq": 2,
            "executed_command_t_s": 0.4,
            "holding": False,
        },
        "camera_image": {
            "kind": "camera_image",
            "version": 1,
            "seq": 1,
            "t_s": 0.25,
            "camera": "left",
            "encoding": "raw",
            "pixels": _arr("|u1", [2, 3, 3], np.arange(18) % 256),
            "data": b"",
        },
        "camera_png": {
            "kind": "camera_image",
            "version": 1,
            "seq": 2,
            "t_s": 0.25,
            "camera": "left",
            "encoding": "png",
            "pixels": None,
            "data": b"\x89PNG\r\n\x1a\n" + bytes(24),
        },
        "rgbd_frame": {
            "kind": "rgbd_frame",
            "version": 1,
            "seq": 4,
            "t_s": 0.3,
            "sensor": "rgbd",
            "rgb": _arr("|u1", [2, 2, 3], np.arange(12) % 256),
            "depth": _arr("<f4", [2, 2], np.array([0.5, 1.0, 0.0, 2.0])),
            "K": _arr("<f8", [3, 3], np.array([[525.0, 0, 1], [0, 525.0, 1], [0, 0, 1]])),
            "T_world_sensor": pose,
        },
        "event": {
            "kind": "event",
            "version": 1,
            "seq": 9,
            "t_s": 0.1,
            "name": "request.image",
            "data": {"camera": "left"},
        },
    }


def _pack(obj: Any) -> bytes:
    out = msgpack.packb(obj, use_bin_type=True)
    assert isinstance(out, bytes)
    return out


_BAD_NUMBERS: list[Any] = [None, True, "1.0", b"\x00", [], {}, [1.0], float("nan"),
                           float("inf"), float("-inf")]  # fmt: skip
_BAD_INTEGERS: list[Any] = [None, True, 1.5, "3", -1, -(2**63), [], float("nan"), 2**64 - 1]
_BAD_TEXT: list[Any] = [None, 1, "", b"left", [], {"a": 1}, True]
_BAD_POSES: list[Any] = [
    None, 1.0, "pose", [], [1.0, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0, 0, 0],
    [0.0] * 7, [2.0, 0, 0, 0, 0, 0, 0], [float("nan"), 0, 0, 0, 0, 0, 0],
    [1.0, 0, 0, 0, float("inf"), 0, 0], [True, 0, 0, 0, 0, 0, 0], ["1", 0, 0, 0, 0, 0, 0],
    [[1.0], 0, 0, 0, 0, 0, 0], [1e308, 1e308, 0, 0, 0, 0, 0],
]  # fmt: skip
_BAD_MAPS: list[Any] = [None, [], "x", 1, {"": 1}, {"a": float("nan")}, {"a": [1]},
                        {"a": {"b": 1}}, {"a": None}, {"a": b"x"}]  # fmt: skip


def _bad_arrays(dtype: str, shape: list[int]) -> list[Any]:
    n = int(np.prod(shape))
    item = np.dtype(dtype).itemsize
    good = bytes(n * item)
    out: list[Any] = [
        None, 1.0, "x", [], [dtype, shape], [dtype, shape, good, 1],
        ["O", shape, good], [">f8", shape, good], ["<i8", shape, good], [1, shape, good],
        [dtype, "3", good], [dtype, [True] * len(shape), good], [dtype, [-1], good],
        [dtype, [1.5], good], [dtype, [1, 1, 1, 1], good], [dtype, shape, good[:-1]],
        [dtype, shape, "text"], [dtype, shape, None],
        [dtype, [2**32, 2**32], b""], [dtype, [2**32, 2**32, 0], b""],
        [dtype, [0, 2**62, 4], b""], [dtype, [2**63], b""], [dtype, [2**64 - 1], b""],
        [dtype, [0, 2**63, 2**63], b""], [dtype, [2**31, 2**31, 2**2], b""],
        [dtype, [2**33, 2**33, 2**33], good], [dtype, [0, 2**64 - 1], b""],
        [dtype, [2**40, 2**40], good],
    ]  # fmt: skip
    if dtype[1] == "f":
        out.append([dtype, shape, np.full(n, np.nan, dtype=np.dtype(dtype)).tobytes()])
        out.append([dtype, shape, np.full(n, np.inf, dtype=np.dtype(dtype)).tobytes()])
    return out


_FIELD_ATTACKS: dict[str, Any] = {
    "seq": _BAD_INTEGERS,
    "session_id": _BAD_INTEGERS,
    "executed_command_seq": [v for v in _BAD_INTEGERS if v is not None],
    "t_s": _BAD_NUMBERS,
    "expires_s": [*_BAD_NUMBERS, 0.5],  # 0.5: before t_s = 1.0
    "executed_command_t_s": [v for v in _BAD_NUMBERS if v is not None],
    "gripper_target_m": [*_BAD_NUMBERS, -0.01],
    "gripper_force_n": [*_BAD_NUMBERS, -1.0],
    "gripper_opening_m": [*_BAD_NUMBERS, -0.01],
    "mode": [None, 1, "fly", "", ["move"], b"move"],
    "holding": [None, 1, 0, "true", [], 1.0],
    "camera": _BAD_TEXT,
    "sensor": _BAD_TEXT,
    "name": _BAD_TEXT,
    "encoding": [None, 1, "gif", "", ["raw"], b"raw"],
    "data": [],  # per kind below
    "task_state": _BAD_MAPS,
}


def _field_inputs(wires: dict[str, dict[str, Any]]) -> list[Input]:
    out: list[Input] = []
    for label, wire in wires.items():
        for name, value in wire.items():
            if name in ("kind", "version"):
                continue
            if isinstance(value, list) and len(value) == 3 and isinstance(value[0], str):
                attacks = _bad_arrays(value[0], value[1])
            elif name.startswith("T_world"):
                attacks = _BAD_POSES
            elif name == "data":
                attacks = _BAD_MAPS if label == "event" else [None, 1, "png", [], b"GIF89a"]
            elif name == "pixels" and value is None:
                attacks = [1, "x", ["|u1", [1, 1, 3], bytes(3)]]
            else:
                attacks = _FIELD_ATTACKS[name]
            for i, bad in enumerate(attacks):
                w = dict(wire)
                w[name] = bad
                out.append((f"field {label}.{name} #{i}", _pack(w), "error"))
        for i, (key, val) in enumerate(
            [("kind", "teleport"), ("kind", None), ("kind", 3), ("version", wire["version"] + 1),
             ("version", None), ("version", "1"), ("extra", 1)]
        ):  # fmt: skip
            w = dict(wire)
            w[key] = val
            out.append((f"header {label} #{i}", _pack(w), "error"))
        for name in wire:
            w = {k: v for k, v in wire.items() if k != name}
            out.append((f"missing {label}.{name}", _pack(w), "error"))
    return out


def _mutations(rng: np.random.Generator, label: str, data: bytes) -> list[Input]:
    out: list[Input] = []
    for i in range(N_MUTATIONS_PER_KIND):
        b = bytearray(data)
        op = i % 5
        if op == 0:  # flip 1-3 bytes
            for _ in range(int(rng.integers(1, 4))):
                b[int(rng.integers(len(b)))] = int(rng.integers(256))
        elif op == 1:  # insert
            at = int(rng.integers(len(b) + 1))
            b[at:at] = bytes(rng.integers(0, 256, int(rng.integers(1, 9))).astype(np.uint8))
        elif op == 2:  # delete
            at = int(rng.integers(len(b)))
            del b[at : at + int(rng.integers(1, 9))]
        elif op == 3:  # truncate
            b = b[: int(rng.integers(len(b)))]
        else:  # append garbage
            b += bytes(rng.integers(0, 256, int(rng.integers(1, 17))).astype(np.uint8))
        out.append((f"mutate {label} #{i}", bytes(b), "any"))
    return out


def _random_value(rng: np.random.Generator, depth: int = 0) -> Any:
    k = int(rng.integers(0, 12 if depth < 3 else 8))
    if k == 0:
        return None
    if k == 1:
        return bool(rng.integers(2))
    if k == 2:
        return int(rng.integers(-(2**63), 2**63 - 1, dtype=np.int64))
    if k == 3:
        return int(rng.integers(0, 2**64 - 1, dtype=np.uint64))
    if k == 4:
        return float(rng.choice([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e308, 5e-324, 1.5]))
    if k == 5:
        return "".join(chr(int(c)) for c in rng.integers(32, 0x2FF, int(rng.integers(0, 8))))
    if k == 6:
        return bytes(rng.integers(0, 256, int(rng.integers(0, 16))).astype(np.uint8))
    if k == 7:
        return msgpack.ExtType(int(rng.integers(0, 128)), b"\x01\x02")
    if k in (8, 9):
        return [_random_value(rng, depth + 1) for _ in range(int(rng.integers(0, 8)))]
    return {
        str(_random_value(rng, depth + 1))[:8]: _random_value(rng, depth + 1)
        for _ in range(int(rng.integers(0, 6)))
    }


def _random_inputs(rng: np.random.Generator, wires: dict[str, dict[str, Any]]) -> list[Input]:
    out: list[Input] = []
    for i in range(N_RANDOM_STRUCTURES):
        if i % 2 == 0:
            obj = _random_value(rng)
        else:  # a real kind and version, random values for its fields
            label = list(wires)[i % len(wires)]
            obj = {k: (v if k in ("kind", "version") else _random_value(rng))
                   for k, v in wires[label].items()}  # fmt: skip
        out.append((f"random #{i}", _pack(obj), "any"))
    # Deep nesting and a timestamp extension with a bad length.
    out.append(("nested 100000 deep", b"\x91" * 100_000 + b"\xc0", "error"))
    out.append(("map nested 100000 deep", b"\x81\xa1a" * 100_000 + b"\xc0", "error"))
    out.append(("bad timestamp ext", b"\xd6\xff\x00", "error"))
    out.append(("huge declared bin", b"\xc6\xff\xff\xff\xff", "error"))
    out.append(("huge declared array", b"\xdd\xff\xff\xff\xff", "error"))
    return out


# --------------------------------------------------------------------------- fixed layout
# Since issue 11 a command and a site state travel in a fixed binary layout (the layout
# written down in teletwin.link.fixed_wire's docstring, packed here by hand with struct):
# tag, version, then numbers at fixed offsets. A tree before it reads these as msgpack.
_COMMAND_FIXED = "<BBBQQ11d"  # tag "C", version 2, mode, seq, session_id, 11 doubles
_STATE_HEAD = "<BBBBIQQ"  # tag "S", version 1, flags, n, task bytes, seq, executed seq
_STATE_DOUBLES = 18  # t_s, executed t_s, pose (7), opening, fingers (2), wrench (6)


def _fixed_command(
    *, tag: int = 0x43, version: int = 2, mode: int = 0, seq: int = 3, doubles=None
) -> bytes:
    d = doubles or [1.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.45, 0.0, 0.6, 0.02, 10.0]
    return struct.pack(_COMMAND_FIXED, tag, version, mode, seq, 7, *d)


def _fixed_state(
    *, version: int = 1, flags: int = 6, n: int = 4, task: bytes | None = None, doubles=None
) -> bytes:
    t = _pack({"lever.angle_rad": 0.1, "fan.on": False}) if task is None else task
    d = doubles or [0.5, 0.4, 1.0, 0, 0, 0, 0.45, 0.0, 0.6, 0.04, 1.0, 1.5, *range(6)]
    q = [0.1, 0.2, 0.3, 0.4][:n] + [0.0] * max(0, n - 4)
    qd = [0.0] * n
    head = struct.pack(_STATE_HEAD, 0x53, version, flags, n, len(t), 7, 2)
    return head + struct.pack(f"<{_STATE_DOUBLES + 2 * n}d", *d, *q, *qd) + t


def _fixed_inputs(rng: np.random.Generator) -> list[Input]:
    """Valid fixed-layout messages, their mutations, and a wrong value in every slot."""
    good = {"command_fixed": _fixed_command(), "site_state_fixed": _fixed_state()}
    out: list[Input] = [(f"valid {k}", v, "any") for k, v in good.items()]
    for label, data in good.items():
        out += _mutations(rng, label, data)
    bad_doubles = [float("nan"), float("inf"), float("-inf")]
    cmd = [1.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.45, 0.0, 0.6, 0.02, 10.0]
    for i in range(len(cmd)):
        for j, v in enumerate(bad_doubles):
            d = list(cmd)
            d[i] = v
            out.append((f"fixed command double {i} #{j}", _fixed_command(doubles=d), "error"))
    for i, (slot, v) in enumerate(
        [(0, 3.0), (2, 0.0), (2, 2.0), (9, -0.01), (10, -1.0)]  # expiry before t; |q| 0, 2
    ):  # fmt: skip
        d = list(cmd)
        d[slot] = v
        out.append((f"fixed command value #{i}", _fixed_command(doubles=d), "error"))
    for i, kw in enumerate(
        [{"version": 1}, {"version": 3}, {"version": 255}, {"mode": 2}, {"mode": 255},
         {"seq": 2**63}, {"seq": 2**64 - 1}]
    ):  # fmt: skip
        out.append((f"fixed command header #{i}", _fixed_command(**kw), "error"))
    st = [0.5, 0.4, 1.0, 0, 0, 0, 0.45, 0.0, 0.6, 0.04, 1.0, 1.5, *range(6)]
    for i in range(len(st)):
        for j, v in enumerate(bad_doubles):
            d = [float(x) for x in st]
            d[i] = v
            out.append((f"fixed state double {i} #{j}", _fixed_state(doubles=d), "error"))
    for i, kw in enumerate(
        [{"version": 0}, {"version": 2}, {"flags": 8}, {"flags": 255}, {"flags": 0},
         {"task": b"\x91\x01"}, {"task": b"\xc1"}, {"task": _pack({"a": float("nan")})},
         {"task": _pack({"a": [1]})}, {"task": b""}]
    ):  # fmt: skip  # flags 0: executed seq / t flagged absent but not 0
        out.append((f"fixed state header #{i}", _fixed_state(**kw), "error"))
    for i, (n, cut) in enumerate([(4, 1), (4, 8), (0, 0), (255, 0), (4, -1)]):
        data = _fixed_state(n=n)
        if cut > 0:
            data = data[:-cut]
        elif cut < 0:
            data = data + b"\x00"
        expect = "any" if cut == 0 else "error"
        out.append((f"fixed state size #{i}", data, expect))
    return out


def inputs() -> list[Input]:
    """Every decoder attack, deterministic."""
    rng = np.random.default_rng(SEED)
    wires = _valid_wires()
    out: list[Input] = [(f"valid {k}", _pack(w), "any") for k, w in wires.items()]
    for label, wire in wires.items():
        out += _mutations(rng, label, _pack(wire))
    out += _random_inputs(rng, wires)
    out += _field_inputs(wires)
    out += _fixed_inputs(np.random.default_rng(SEED + 11))  # its own stream: the rest unchanged
    return out


LOOP_CASES = ("site loop: shape overflow message", "master loop: shape overflow message")


# --------------------------------------------------------------------------- the worker
def _finite_everywhere(msg: Any) -> bool:
    import dataclasses

    from teletwin.geometry import SE3

    for f in dataclasses.fields(msg):
        v = getattr(msg, f.name)
        if isinstance(v, SE3):
            v = v.wxyz_xyz
        if isinstance(v, np.ndarray) and v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            return False
        if isinstance(v, float) and not np.isfinite(v):
            return False
        if isinstance(v, Mapping) and any(
            isinstance(x, float) and not np.isfinite(x) for x in v.values()
        ):
            return False
    return True


def _decode_outcome(data: bytes, expect: str) -> tuple[str, str]:
    from teletwin.errors import TeletwinError
    from teletwin.link.codec import Decoder, decode

    try:
        Decoder(name="attack")(data)
    except Exception as exc:
        return "traceback", f"Decoder raised {type(exc).__name__}: {exc}"[:200]
    try:
        msg = decode(data)
    except TeletwinError as exc:
        return "clean", str(exc)[:200]
    except Exception as exc:
        return "traceback", f"{type(exc).__name__}: {exc}"[:200]
    if not _finite_everywhere(msg):
        return "silent_wrong", "a non-finite number was decoded"
    if expect == "error":
        return "silent_wrong", "accepted an input it must refuse"
    return "ok", ""


def _overflow_message_bytes() -> bytes:
    wire = _valid_wires()["site_state"]
    wire["q_rad"] = ["<f8", [2**32, 2**32], b""]
    return _pack(wire)


def _loop_outcome(name: str) -> tuple[str, str]:
    from teletwin.missions import Session, SessionConfig
    from teletwin.scene import load_world

    s = Session(load_world("smoke-lever"), seed=0, config=SessionConfig(delay_s=0.02))
    bad = _overflow_message_bytes()  # the site's decoder parses every kind, like the master's
    try:
        if name.startswith("site"):
            s.link.master.send(bad)
        else:
            s.link.site.send(bad)
        s.run_for(0.1)
    except Exception as exc:
        return "traceback", f"{type(exc).__name__}: {exc}"[:200]
    if s.station.state is None:
        return "silent_wrong", "the site stopped reporting"
    return "clean", ""


def _worker(path: str) -> None:
    from teletwin.errors import TeletwinError

    del TeletwinError  # imported first so that a broken tree fails here, loudly
    data = msgpack.unpackb(Path(path).read_bytes(), raw=False)
    results: dict[str, tuple[str, str]] = {}
    for name, blob, expect in data:
        results[name] = _decode_outcome(blob, expect)
    for name in LOOP_CASES:
        results[name] = _loop_outcome(name)
    print(json.dumps(results))


def run_worker(module: str, src: str, tmp: str, *args: str) -> dict[str, tuple[str, str]]:
    """Run ``module._worker(*args)`` in a process importing teletwin from ``src``.

    Returns what it printed as its last line: case name → (outcome, message); ``{}`` if it
    ran longer than ``WORKER_TIMEOUT_S`` (every case then counts as a hang).
    """
    env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{ROOT}", "MUJOCO_GL": "egl"}
    code = f"import sys; from {module} import _worker; _worker(*sys.argv[1:])"
    try:
        proc = subprocess.run(
            [sys.executable, "-c", code, *args],
            cwd=tmp,
            env=env,
            capture_output=True,
            text=True,
            timeout=WORKER_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return {}
    if proc.returncode != 0:
        raise RuntimeError(f"{module} worker failed: {proc.stderr.strip()[-500:]}")
    return {k: (v[0], v[1]) for k, v in json.loads(proc.stdout.splitlines()[-1]).items()}


class _Escaped(Exception):
    """Carries a worker's traceback outcome (and its message) to the harness."""


def to_outcome(results: dict[str, tuple[str, str]], name: str) -> Outcome:
    """A worker's outcome as the harness counts it (a traceback re-raised with its message)."""
    if name not in results:
        return "hang"
    outcome, message = results[name]
    if outcome == "traceback":
        raise _Escaped(message)
    assert outcome in ("ok", "clean", "silent_wrong"), outcome
    return outcome  # type: ignore[return-value]


def attack_src() -> str:
    """The source tree the harness is attacking (``TELETWIN_ATTACK_SRC``), else this one."""
    return os.environ.get("TELETWIN_ATTACK_SRC", str(ROOT / "src"))


@cache
def _results(src: str, tmp: str) -> dict[str, tuple[str, str]]:
    path = Path(tmp) / "link-inputs.msgpack"
    path.write_bytes(_pack([list(x) for x in inputs()]))
    return run_worker("bench.hardening.cases_link", src, tmp, str(path))


def cases(tmp: Path) -> list[Case]:
    names = [name for name, _, _ in inputs()] + list(LOOP_CASES)
    return [
        Case(name=n, call=lambda n=n: to_outcome(_results(attack_src(), str(tmp)), n))
        for n in names
    ]
