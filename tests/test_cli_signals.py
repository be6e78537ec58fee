"""Item 15: SIGINT and SIGTERM at any moment of `cpreplicate train` end it cleanly.

Before the fix a Ctrl-C in the first ~0.6 s (torch and numba loading) aborted inside C++
(`pybind11::error_already_set`), and SIGTERM exited 130 like SIGINT. The console script's
handlers exist ~30 ms after exec (the interpreter's own start-up comes first)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

CLI = str(Path(sys.executable).parent / "cpreplicate")


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("delay", [0.15, 0.4, 0.9])
def test_a_signal_during_start_up_or_training_exits_128_plus_signum(sig, code, delay, tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [CLI, "train", "--gamma", "1.0", "--seeds", "0-1", "--max-episodes", "3000", "--stop", "none", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    for crash in ("Traceback", "pybind11", "terminate called", "core dumped"):
        assert crash not in err
    assert not out.exists()  # an interrupted run writes no outputs (at most its checkpoint)
