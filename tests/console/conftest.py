"""Shared fixtures of the console tests."""

import time
from collections.abc import Callable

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
