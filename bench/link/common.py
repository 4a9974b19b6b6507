"""What the link bench's processes share: one clock, free ports, the message templates."""

from __future__ import annotations

import socket
import time
from pathlib import Path

from teletwin.link import Command, SiteState, decode

__all__ = ["MonotonicClock", "free_port", "load_templates"]


class MonotonicClock:
    """``time.monotonic()``: Linux's CLOCK_MONOTONIC, the same clock in every process of one
    machine, so a stamp taken in one process can be subtracted from one taken in another
    (one-way latency without a round trip). A :class:`teletwin.clock.Clock`."""

    def now_s(self) -> float:
        return time.monotonic()


def free_port() -> int:
    """A free TCP port on 127.0.0.1 (the OS's choice)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def load_templates(directory: Path) -> tuple[SiteState, Command]:
    """The SiteState and Command the parent built (``state.bin``, ``command.bin``, encoded)."""
    state = decode((directory / "state.bin").read_bytes())
    command = decode((directory / "command.bin").read_bytes())
    assert isinstance(state, SiteState) and isinstance(command, Command)
    return state, command
