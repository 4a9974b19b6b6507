"""The README's "Two machines" section runs as written: the site in one terminal, the
master in another (issue 11). The endpoint's port is replaced by a free one; every wait is
bounded; the site is stopped with SIGINT, as Ctrl-C would."""

from __future__ import annotations

import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def two_machine_blocks(text: str) -> tuple[list[str], list[str]]:
    """The commands of the section's two ``sh`` blocks: the site's and the master's."""
    section = text.split("### Two machines", 1)[1].split("\n#", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 2, "the section has one block per terminal"
    lines = [
        [ln.partition("  #")[0].strip() for ln in b.splitlines() if ln.strip()] for b in blocks
    ]
    return lines[0], lines[1]


def line_with(proc: subprocess.Popen[str], text: str, timeout_s: float) -> str | None:
    """The first line on the process's stdout that contains ``text``, or None if none came
    within ``timeout_s`` (other lines, such as viser's banner, are skipped)."""
    got: list[str] = []
    done = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            if text in line:
                got.append(line.strip())
                break
        done.set()

    threading.Thread(target=read, daemon=True).start()
    return got[0] if done.wait(timeout_s) and got else None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_section_has_a_site_and_a_master_on_one_endpoint() -> None:
    site, master = two_machine_blocks((ROOT / "README.md").read_text())
    assert site[0].startswith("teletwin keys init out/")
    assert site[-1].startswith("teletwin site serve ")
    endpoint = re.search(r"--listen (\S+)", site[-1])
    assert endpoint is not None and endpoint[1].startswith(("tls/127.0.0.1:", "tcp/127.0.0.1:"))
    assert all(f"--site {endpoint[1]}" in m for m in master)
    assert master[0].startswith("teletwin demo ") and "--out out/" in master[0]


@pytest.mark.slow  # a site process and a mission in real time
def test_the_two_terminals_run_as_written(tmp_path: Path) -> None:
    site_cmds, master_cmds = two_machine_blocks((ROOT / "README.md").read_text())
    port = str(free_port())
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env["MUJOCO_GL"] = "egl"

    def argv(command: str) -> list[str]:
        return shlex.split(command.replace(":7447", f":{port}"))

    for command in site_cmds[:-1]:
        proc = subprocess.run(argv(command), cwd=tmp_path, env=env, capture_output=True,
                              text=True, timeout=120)  # fmt: skip
        assert proc.returncode == 0, f"{command}\n{proc.stderr}"
    site = subprocess.Popen(argv(site_cmds[-1]), cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    try:
        assert line_with(site, "site ready", 60.0) == f"site ready on tls/127.0.0.1:{port}"
        demo = master_cmds[0]
        proc = subprocess.run(argv(demo), cwd=tmp_path, env=env, capture_output=True,
                              text=True, timeout=300)  # fmt: skip
        assert proc.returncode == 0, f"{demo}\n{proc.stderr[-3000:]}"
        assert (tmp_path / "out" / "two-machines" / "metrics.json").is_file()
        for command in master_cmds[1:]:  # the console: serves until stopped
            assert command.startswith("teletwin console ")
            console = subprocess.Popen([*argv(command), "--port", "0"], cwd=tmp_path, env=env,
                                       text=True, stdout=subprocess.PIPE,
                                       stderr=subprocess.PIPE)  # fmt: skip
            try:
                line = line_with(console, "teletwin console (", 90.0)
                assert line is not None and "http://127.0.0.1:" in line, line
            finally:
                console.send_signal(signal.SIGINT)
                console.communicate(timeout=30)
    finally:
        site.send_signal(signal.SIGINT)  # Ctrl-C: the site stops cleanly
        _, err = site.communicate(timeout=30)
    assert site.returncode == 0 and "site stopped:" in err
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
