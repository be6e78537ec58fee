"""The `cpreplicate` console script (and `python -m cpreplicate`).

SIGINT and SIGTERM are answered from the first instant: until a command installs its own
handling (`train` turns them into a checkpoint and exit 130/143), either ends the process
with 128 + the signal's number, quietly, even while typer, pydantic or torch are still
being imported. Once the process is exiting (a first signal's, or the command's end), a
further signal ends it at once with the same code: it must not land in an atexit callback
as a traceback, nor in the interpreter's teardown as a death by signal.

A closed stdin, stdout or stderr (`cpreplicate train ... 2>&-`) is reopened on /dev/null
first: Python leaves sys.stderr None then, and the next file opened would take descriptor
2, into which C libraries would write their warnings."""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import sys

_exiting: list[int] = []  # the exit code, once the process is on its way out


class SignalExit(SystemExit):
    """A signal's exit, 128 + its number: a command may say what it kept (cli.handles_bad_input)."""

    def __init__(self, signum: int):
        super().__init__(128 + signum)
        self.signum = signum


def _exit(signum: int, frame) -> None:
    if _exiting:
        os._exit(_exiting[0])
    _exiting.append(128 + signum)
    raise SignalExit(signum)


def _exit_now(signum: int, frame) -> None:
    os._exit(_exiting[0] if _exiting else 128 + signum)


def _last_at_exit() -> None:
    """The last atexit callback (every other one has run): end the process with its exit
    code now. Past this point the interpreter only tears down: it resets Python signal
    handlers to the default (a signal would then kill the process, -SIG instead of the
    code), and its garbage collections over torch's and Ray's objects take seconds that a
    Ctrl-C would wait for; every file the command wrote is closed already."""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, signal.SIG_IGN)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(_exiting[0] if _exiting else 1)


def _code(exc: SystemExit) -> int:
    return 0 if exc.code is None else exc.code if isinstance(exc.code, int) else 1


def reopen_closed_streams() -> None:
    """fds 0-2 that are closed point at /dev/null, and sys.std* that are None at a stream
    on it: output nobody reads is dropped, never a crash."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
    for name, mode in (("stdin", "r"), ("stdout", "w"), ("stderr", "w")):
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, mode, encoding="utf-8"))


def main() -> None:
    signal.signal(signal.SIGTERM, _exit)
    signal.signal(signal.SIGINT, _exit)
    atexit.register(_last_at_exit)  # first registered, last run
    reopen_closed_streams()
    code = 1  # an exception's traceback
    try:
        from cpreplicate.cli import app

        app()
        code = 0
    except SystemExit as exc:
        code = _code(exc)
        raise
    finally:
        if not _exiting:
            _exiting.append(code)
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, _exit_now)


if __name__ == "__main__":
    main()
