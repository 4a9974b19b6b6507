"""Issue 11 §6: RGB-D frames over the link — bytes on the wire, codec time, end-to-end time.

``measure() -> dict`` (called by ``bench/bench_link.py``; ``python -m bench.link_frames``
prints it alone).

Inputs: ``N_FRAMES`` frames of the simulated Kinect (space-ball's default world, seed 0, one
frame every 50 ms of simulated time, so each has fresh Kinect noise and drop-outs), 640×480,
made into :class:`~teletwin.link.RgbdFrame` as the site server does (float32 metres).

* size — raw: the frame's arrays, ``rgb`` uint8 + ``depth`` float32 (what wire version 1
  carried, plus a few hundred bytes of header); on the wire: ``len(encode(frame))``, colour
  as PNG (lossless, the default) and as JPEG (the option); ratio = wire / raw.
* codec — ``encode`` and ``decode`` of each frame, ``time.perf_counter``, p50 / p90 / max over
  the frames (after one warm-up frame), beside the CPU time the process spent on them
  (``time.process_time``: what the wall time would be on an idle machine, since the 2
  shared cores here are often busy), and the worst depth error against the sent float32
  (goal: within the 0.05 mm of half a 0.1 mm step).
* two processes over Zenoh on 127.0.0.1 (a free port) — a child process is the site; it
  sends ``N_E2E`` frames with :class:`~teletwin.link.ZenohEndpoint` (encode; its bulk
  sender thread cuts 60 KiB chunks and puts them), 0.3 s apart, stamping
  ``time.monotonic()`` (Linux's CLOCK_MONOTONIC, one clock for every process of the
  machine) just before ``send``; the parent (master) polls ``receive()`` every millisecond
  and stamps after it returned the decoded frame. Beside it, the peer: the same frames' raw
  arrays (``rgb`` + ``depth`` bytes, 2.15 MB) as one raw Zenoh put with the frames' QoS
  (DATA_LOW, block), stamped at the subscriber callback.
* emulated 1 Mbit/s — the site wraps its endpoint in an
  :class:`~teletwin.link.EmulatedEndpoint` with 125,000 bytes/s outgoing and sends one frame
  (pumping every 2 ms); the master samples ``progress()`` every 0.25 s. Expected time =
  bytes on the emulated line / 125,000.

Goals (issue 11): wire ≤ 40 % of raw, encode + decode ≤ 30 ms for a 640×480 frame.
Rerun on a quiet machine: the 2 cores here are shared.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from bench.link.common import MonotonicClock, free_port
from teletwin.geometry import SE3
from teletwin.link import (
    Command,
    EmulatedEndpoint,
    LinkConfig,
    RgbdFrame,
    SiteState,
    decode,
    encode,
)
from teletwin.link.chunks import CHUNK_HEADER_BYTES, DEFAULT_CHUNK_BYTES
from teletwin.link.zenoh_config import build_zenoh_config, open_zenoh_session
from teletwin.link.zenoh_link import SiteKeys, ZenohEndpoint

__all__ = ["measure"]

ROOT = Path(__file__).resolve().parent.parent
WORLD = "space-ball"
SEED = 0
N_FRAMES = 24
N_E2E = 10
FRAME_PERIOD_S = 0.3
ONE_MBIT_S = 125_000.0  # bytes/s
PEER_TIMEOUT_S = 20.0
CHILD_TIMEOUT_S = 120.0
GOAL_RATIO = 0.40
GOAL_CODEC_MS = 30.0
SITE_ID = "bench-frames"
RAW_KEY = f"bench/{SITE_ID}/raw"


def measure() -> dict[str, Any]:
    """Sizes, codec times and end-to-end times of simulated Kinect frames (see module)."""
    frames = capture_frames(N_FRAMES)
    out: dict[str, Any] = {
        "load_average_1_min_at_start": round(os.getloadavg()[0], 2),
        "inputs": (
            f"{len(frames)} frames of the simulated Kinect ({WORLD!r} default world, seed "
            f"{SEED}, 50 ms apart), {frames[0].rgb.shape[1]}×{frames[0].rgb.shape[0]}"
        ),
        "codec": {enc: codec_numbers(frames, enc) for enc in ("png", "jpeg")},
    }
    with tempfile.TemporaryDirectory(prefix="teletwin-frames-") as tmp:
        path = Path(tmp) / "frames.npz"
        save_frames(path, frames)
        out["two_processes"] = two_processes(path, frames)
    out["load_average_1_min_at_end"] = round(os.getloadavg()[0], 2)
    png = out["codec"]["png"]
    out["goals"] = {
        "ratio_max": GOAL_RATIO,
        "encode_plus_decode_ms_max": GOAL_CODEC_MS,
        "ratio_met": png["ratio_p50"] <= GOAL_RATIO,
        "codec_ms_met": png["encode_plus_decode_ms_p50"] <= GOAL_CODEC_MS,
        "codec_cpu_ms_met": png["encode_plus_decode_cpu_ms"]["p50"] <= GOAL_CODEC_MS,
    }
    return out


# ----------------------------------------------------------------------------- frames
def capture_frames(n: int) -> list[RgbdFrame]:
    from teletwin.clock import SimClock
    from teletwin.scene import load_world
    from teletwin.sim import SimSite

    clock = SimClock()
    site = SimSite(load_world(WORLD), clock=clock, seed=SEED)
    frames = []
    try:
        clock.advance(0.2)  # free bodies settle, as `teletwin site capture`
        site.step()
        for seq in range(n):
            f = site.rgbd()
            frames.append(
                RgbdFrame(
                    seq=seq,
                    t_s=f.stamp_s,
                    sensor=f.camera.name,
                    rgb=f.rgb,
                    depth=np.asarray(f.depth_m, dtype=np.float32),
                    K=f.camera.intrinsics.K,
                    T_world_sensor=f.camera.T_world_camera,
                )
            )
            clock.advance(0.05)
            site.step()
    finally:
        site.close()
    return frames


def raw_bytes(frame: RgbdFrame) -> int:
    return int(frame.rgb.nbytes + frame.depth.nbytes)


def with_encoding(frame: RgbdFrame, encoding: str) -> RgbdFrame:
    return RgbdFrame(**{**vars(frame), "rgb_encoding": encoding})


def codec_numbers(frames: list[RgbdFrame], encoding: str) -> dict[str, Any]:
    frames = [with_encoding(f, encoding) for f in frames]
    decode(encode(frames[0]))  # warm-up: OpenCV's first call loads its codecs
    enc_ms, dec_ms, cpu_ms, sizes, depth_err_m, rgb_err = [], [], [], [], 0.0, 0.0
    for f in frames:
        c0 = time.process_time()
        t0 = time.perf_counter()
        data = encode(f)
        t1 = time.perf_counter()
        back = decode(data)
        t2 = time.perf_counter()
        cpu_ms.append((time.process_time() - c0) * 1e3)
        assert isinstance(back, RgbdFrame)
        enc_ms.append((t1 - t0) * 1e3)
        dec_ms.append((t2 - t1) * 1e3)
        sizes.append(len(data))
        depth_err_m = max(depth_err_m, float(np.max(np.abs(back.depth_m() - f.depth_m()))))
        if not np.array_equal(back.depth == 0, f.depth == 0):
            raise AssertionError("invalid depth did not stay invalid")
        rgb_err = max(rgb_err, float(np.mean(np.abs(back.rgb.astype(int) - f.rgb))))
    total = np.add(enc_ms, dec_ms)
    raw = raw_bytes(frames[0])
    return {
        "raw_bytes": raw,
        "wire_bytes_p50": int(np.median(sizes)),
        "wire_bytes_max": int(np.max(sizes)),
        "ratio_p50": round(float(np.median(sizes)) / raw, 4),
        "encode_ms": _stats(enc_ms),
        "decode_ms": _stats(dec_ms),
        "encode_plus_decode_ms_p50": round(float(np.median(total)), 2),
        "encode_plus_decode_ms_max": round(float(np.max(total)), 2),
        "encode_plus_decode_cpu_ms": _stats(cpu_ms),
        "depth_error_max_mm": round(depth_err_m * 1e3, 5),
        "rgb_mean_abs_error_max": round(rgb_err, 3),
    }


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values)
    return {
        "p50": round(float(np.median(a)), 2),
        "p90": round(float(np.percentile(a, 90)), 2),
        "max": round(float(a.max()), 2),
        "n": len(a),
    }


def save_frames(path: Path, frames: list[RgbdFrame]) -> None:
    np.savez(
        path,
        rgb=np.stack([f.rgb for f in frames]),
        depth=np.stack([f.depth for f in frames]),
        K=frames[0].K,
        T=frames[0].T_world_sensor.wxyz_xyz,
    )


def load_frames(path: Path) -> list[RgbdFrame]:
    z = np.load(path)
    pose = SE3(np.asarray(z["T"], dtype=np.float64))
    return [
        RgbdFrame(seq, 0.0, "rgbd", rgb, depth, z["K"], pose)
        for seq, (rgb, depth) in enumerate(zip(z["rgb"], z["depth"], strict=True))
    ]


# ----------------------------------------------------------------------------- processes
def two_processes(path: Path, frames: list[RgbdFrame]) -> dict[str, Any]:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    stamps = path.with_name("stamps.json")
    env = dict(os.environ, PYTHONPATH=f"{ROOT / 'src'}{os.pathsep}{ROOT}")
    child = subprocess.Popen(
        [sys.executable, "-m", "bench.link_frames", "--site", endpoint, str(path), str(stamps)],
        cwd=ROOT,
        env=env,
    )
    clock = MonotonicClock()
    keys = SiteKeys(SITE_ID)
    ours: dict[int, float] = {}
    raw: dict[int, float] = {}
    progress: list[tuple[float, float]] = []
    emulated: dict[str, Any] = {}
    try:
        with open_zenoh_session(build_zenoh_config(connect=[endpoint])) as session:
            master = ZenohEndpoint(session, keys, role="master", clock=clock)
            sub = session.declare_subscriber(
                RAW_KEY,
                lambda s: raw.setdefault(int.from_bytes(s.payload.to_bytes()[:8], "little"),
                                         time.monotonic()),
            )  # fmt: skip
            master.wait_for_peer(PEER_TIMEOUT_S)
            _handshake(master)
            deadline = time.monotonic() + CHILD_TIMEOUT_S
            emulated_seq = N_E2E
            next_sample_s = 0.0
            while time.monotonic() < deadline and child.poll() is None:
                for r in master.receive():
                    if isinstance(r.message, RgbdFrame):
                        ours.setdefault(r.message.seq, time.monotonic())
                now = time.monotonic()
                if now >= next_sample_s:
                    next_sample_s = now + 0.25
                    for p in master.progress():
                        progress.append((now, p.bytes_received / p.total_bytes))
                time.sleep(0.001)
            sub.undeclare()
            emulated["chunk_drops"] = dict(master.reassembler.dropped)
            master.close()
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(10.0)
    sent = json.loads(stamps.read_text()) if stamps.exists() else {}
    ours_ms = [(ours[s] - t) * 1e3 for s, t in _seq_items(sent.get("ours", {})) if s in ours]
    raw_ms = [(raw[s] - t) * 1e3 for s, t in _seq_items(sent.get("raw", {})) if s in raw]
    wire = len(encode(frames[0]))
    out: dict[str, Any] = {
        "endpoint": "tcp/127.0.0.1 (free port), peer mode",
        "frames_sent": N_E2E,
        "ours": {"received": len(ours_ms), **_stats(ours_ms)} if ours_ms else {"received": 0},
        "raw_zenoh_put_of_the_arrays": (
            {"bytes": raw_bytes(frames[0]), "received": len(raw_ms), **_stats(raw_ms)}
            if raw_ms
            else {"received": 0}
        ),
    }
    t_sent = sent.get("emulated_send_s")
    if t_sent is not None and emulated_seq in ours:
        n_chunks = -(-wire // (DEFAULT_CHUNK_BYTES - CHUNK_HEADER_BYTES))
        line_bytes = wire + n_chunks * (CHUNK_HEADER_BYTES + len(f"rgbd\0{keys.rgbd}\0"))
        trace = [(round(t - t_sent, 2), round(f, 3)) for t, f in progress if t >= t_sent]
        emulated.update(
            {
                "bandwidth_bytes_per_s": ONE_MBIT_S,
                "wire_bytes": wire,
                "chunks": n_chunks,
                "expected_s": round(line_bytes / ONE_MBIT_S, 3),
                "end_to_end_s": round(ours[emulated_seq] - t_sent, 3),
                "progress_s_fraction": trace,
            }
        )
    out["emulated_1_mbit_s"] = emulated
    return out


def _seq_items(d: dict[str, float]) -> list[tuple[int, float]]:
    return [(int(k), float(v)) for k, v in d.items()]


def _handshake(master: ZenohEndpoint) -> None:
    """Until both directions' subscriptions are live: the site sends states until it
    receives a command, which the master sends for each state."""
    deadline = time.monotonic() + PEER_TIMEOUT_S
    cmd = Command(0, 0.0, 1e9, SE3.identity(), 0.04)
    while time.monotonic() < deadline:
        if any(isinstance(r.message, SiteState) for r in master.receive()):
            master.send(cmd)
            return
        time.sleep(0.01)
    raise SystemExit("link_frames: the site process never said hello")


def site_process(endpoint: str, frames_path: Path, stamps_path: Path) -> None:
    """The child: the site's side of :func:`two_processes`."""
    frames = load_frames(frames_path)
    clock = MonotonicClock()
    keys = SiteKeys(SITE_ID)
    hello = SiteState(
        seq=0, t_s=0.0, q_rad=np.zeros(7), qd_rad_per_s=np.zeros(7), T_world_ee=SE3.identity(),
        gripper_opening_m=0.0, finger_force_n=np.zeros(2), wrist_wrench_n_nm=np.zeros(6),
    )  # fmt: skip
    sent: dict[str, Any] = {"ours": {}, "raw": {}}
    with open_zenoh_session(build_zenoh_config(listen=[endpoint])) as session:
        site = ZenohEndpoint(session, keys, role="site", clock=clock)
        raw_pub = session.declare_publisher(
            RAW_KEY,
            priority=zenoh.Priority.DATA_LOW,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        site.wait_for_peer(PEER_TIMEOUT_S, what="the master")
        deadline = time.monotonic() + PEER_TIMEOUT_S
        while not site.receive():
            if time.monotonic() > deadline:
                raise SystemExit("link_frames site: no command from the master")
            site.send(hello)
            time.sleep(0.05)
        for i in range(N_E2E):  # ours: encode + chunks + puts
            f = frames[i % len(frames)]
            f = RgbdFrame(**{**vars(f), "seq": i})
            time.sleep(FRAME_PERIOD_S)
            sent["ours"][i] = time.monotonic()
            site.send(f)
        for i in range(N_E2E):  # the peer: the raw arrays in one put
            f = frames[i % len(frames)]
            payload = i.to_bytes(8, "little") + f.rgb.tobytes() + f.depth.tobytes()
            time.sleep(FRAME_PERIOD_S)
            sent["raw"][i] = time.monotonic()
            raw_pub.put(payload)
        time.sleep(FRAME_PERIOD_S)
        emu = EmulatedEndpoint(
            site,
            clock,
            np.random.default_rng(0),
            outgoing=LinkConfig(bandwidth_bytes_per_s=ONE_MBIT_S),
            incoming=LinkConfig(),
        )
        f = RgbdFrame(**{**vars(frames[0]), "seq": N_E2E})
        sent["emulated_send_s"] = time.monotonic()
        emu.send(f)
        deadline = time.monotonic() + 60.0
        while emu.stats()["out_bulk"].in_flight and time.monotonic() < deadline:
            emu.pump()
            time.sleep(0.002)
        site.wait_sent(30.0)
        time.sleep(1.0)  # the last chunk reaches the master
        raw_pub.undeclare()
        site.close()
    stamps_path.write_text(json.dumps(sent))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.link_frames")
    parser.add_argument("--site", metavar="ENDPOINT", help="run as the site process")
    parser.add_argument("frames", nargs="?")
    parser.add_argument("stamps", nargs="?")
    args = parser.parse_args(argv)
    if args.site:
        site_process(args.site, Path(args.frames), Path(args.stamps))
        return 0
    print(json.dumps(measure(), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
