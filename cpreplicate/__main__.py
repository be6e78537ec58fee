"""The `cpreplicate` console script (and `python -m cpreplicate`).

SIGINT and SIGTERM are answered from the first instant: until a command installs its own
handling (`train` turns them into a checkpoint and exit 130/143), either ends the process
with 128 + the signal's number, quietly, even while typer, pydantic or torch are still
being imported."""

from __future__ import annotations

import signal


def _exit(signum: int, frame) -> None:  # noqa: ARG001
    raise SystemExit(128 + signum)


def main() -> None:
    signal.signal(signal.SIGTERM, _exit)
    signal.signal(signal.SIGINT, _exit)
    from cpreplicate.cli import app

    app()


if __name__ == "__main__":
    main()
