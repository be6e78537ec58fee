"""SIGINT/SIGTERM as a flag that long-running loops poll, instead of an exception.

Python runs a signal handler between bytecodes, wherever the main thread is. The default
SIGINT handler raises KeyboardInterrupt there, which may be inside a torch or numba
callback (C++ then aborts with `pybind11::error_already_set`) or halfway through a file
write. `InterruptFlag` only records the signal; the training loop checks it between
episodes, saves a checkpoint and stops cleanly.

This module imports nothing heavy, so the CLI can install the flag first thing, before
torch and numba take their ~0.6 s to import, and hand it to `reinforce.train`.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class InterruptFlag:
    """Context manager: while active, SIGINT/SIGTERM set `signum` (the last signal
    received) instead of interrupting. The previous handlers come back on exit."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, object] = {}

    def __enter__(self) -> "InterruptFlag":
        for sig in SIGNALS:
            try:
                self._old[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: signals go to the main thread anyway
                pass
        return self

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.signum = signum

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)  # type: ignore[arg-type]  # typeshed omits None, which getsignal returns for a C handler
        self._old.clear()

    @property
    def raised(self) -> bool:
        return self.signum is not None

    @contextlib.contextmanager
    def immediate(self, message: str):
        """For a phase with nothing to save and no loop that polls the flag (evaluating,
        scoring): a signal recorded before or arriving during the block raises
        StageInterrupted(message) at once, instead of being recorded and ignored until the
        phase ends. Only around numpy, numba and torch work that calls no Python back from
        C++, where an exception raised between bytecodes is safe."""

        def stop(signum: int, frame: FrameType | None) -> None:
            self.signum = signum
            raise StageInterrupted(message, signum)

        if self.signum is not None:
            raise StageInterrupted(message, self.signum)
        installed = []
        try:
            for sig in self._old:  # only where this flag handles signals (the main thread)
                signal.signal(sig, stop)
                installed.append(sig)
            yield
        finally:
            for sig in installed:
                signal.signal(sig, self._handle)


class StageInterrupted(Exception):
    """A signal stopped a command's work after it saved what can be resumed; the message
    says where. `exit_code` is the shell's code for the signal, 128 + signum."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum, self.exit_code = signum, 128 + signum


def die_with_parent(parent: int) -> None:
    """Have the kernel SIGKILL this process when `parent` (the process that started it)
    dies (Linux PR_SET_PDEATHSIG): a worker must not outlive a driver that was killed, to
    go on training as an orphan, writing shard checkpoints beside a resumed run's or taking
    the cores from a rerun's wall times."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # it died before that took effect
        os._exit(1)
