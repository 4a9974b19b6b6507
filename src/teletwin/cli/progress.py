"""Progress lines for long steps, on stderr so ``--json`` output stays clean."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """``with progress.step("calibrating"): ...`` prints ``[2/5] calibrating … 0.12 s``."""

    def __init__(
        self,
        total: int,
        *,
        stream: TextIO | None = None,
        quiet: bool = False,
        timer: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.total = total
        self.done = 0
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self._timer = timer
        self._open = False

    @contextmanager
    def step(self, what: str) -> Iterator[None]:
        self.done += 1
        t0 = self._timer()
        if not self.quiet:
            print(f"[{self.done}/{self.total}] {what} …", end="", file=self.stream, flush=True)
        self._open = True
        try:
            yield
        except BaseException:
            self._open = False
            if not self.quiet:
                print(" failed", file=self.stream, flush=True)
            raise
        self._open = False
        if not self.quiet:
            print(f" {self._timer() - t0:.2f} s", file=self.stream, flush=True)

    def note(self, text: str) -> None:
        """A detail line; inside an open step it starts on a fresh line."""
        if not self.quiet:
            lead = "\n" if self._open else ""
            print(
                f"{lead}      {text}", end="" if self._open else "\n", file=self.stream, flush=True
            )
