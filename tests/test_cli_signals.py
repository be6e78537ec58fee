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


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("delay", [0.15, 0.4, 0.9])
def test_a_signal_during_start_up_or_training_exits_128_plus_signum(sig, code, delay, tmp_path):
    out = tmp_path / "run"  # a run of about 10 s of training: still under way at every delay
    proc = subprocess.Popen(
        [CLI, "train", "--gamma", "1.0", "--seeds", "0-39", "--max-episodes", "10000", "--stop", "none", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    for crash in ("Traceback", "pybind11", "terminate called", "core dumped"):
        assert crash not in err
    assert not out.exists()  # an interrupted run writes no outputs (at most its checkpoint)


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.3, 1.0, 2.5])
def test_int_term_int_within_10_ms_exit_quietly_with_a_signals_code(delay, tmp_path):
    """Issue 19: a burst of signals in any phase (imports, start-up, training, the exit
    itself) exits 130 or 143, never by the signal (-2/-15), never with an atexit traceback.
    The run is long enough (about 10 s of one core's training) to be still training at the
    last delay: without torch to import, 2 seeds x 3000 episodes end within 2 s."""
    proc = subprocess.Popen(
        [CLI, "train", "--gamma", "1.0", "--seeds", "0-39", "--max-episodes", "10000", "--stop", "none", "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(delay)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGINT):
        proc.send_signal(sig)
        time.sleep(0.004)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode in (130, 143), (proc.returncode, err)
    for crash in ("Traceback", "Exception ignored", "atexit"):
        assert crash not in err


@pytest.mark.slow
def test_a_closed_stderr_never_crashes_a_command(tmp_path):
    """`cpreplicate train ... 2>&-`: Python starts with sys.stderr None."""
    cmd = f"'{CLI}' train --gamma 0.9 --seed 0 --max-episodes 3 --workers 1 --out '{tmp_path}/run' 2>&-"
    proc = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "wrote" in proc.stdout, proc.stdout
    assert (tmp_path / "run" / "summary.json").is_file()
    cmd = f"'{CLI}' baseline --controller nope 2>&- >&-"  # an error with both closed: still exit 2
    assert subprocess.run(["bash", "-c", cmd], timeout=120).returncode == 2
