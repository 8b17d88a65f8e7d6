"""Stopping a run cleanly: the first SIGINT / SIGTERM asks for a checkpoint at the next
iteration boundary, a second one aborts at once (as ``agents.train`` promises on Ctrl-C)."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["Aborted", "StopFlag"]


class Aborted(BaseException):
    """A second SIGINT / SIGTERM: stop at once, without the checkpoint the first one asked for
    (a BaseException, like KeyboardInterrupt, so that no handler of errors swallows it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


class StopFlag:
    """SIGINT / SIGTERM request a stop at the next iteration boundary; a second one aborts."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def _handler(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise Aborted(signum)
        self.signum = signum

    @contextmanager
    def installed(self) -> Iterator[StopFlag]:
        old: dict[int, Any] = {}
        try:
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, self._handler)
        except ValueError:  # not the main thread: no handlers, no graceful stop
            pass
        try:
            yield self
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)
