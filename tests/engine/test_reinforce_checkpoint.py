"""Checkpoints: never code, never silently wrong, never lost unasked; signals before and during a run."""

from __future__ import annotations

import hashlib
import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from cpreplicate.engine import batch, checkpoints, reinforce, shards
from cpreplicate.dataio import torchfile
from cpreplicate.dataio.config import TrainParams
from cpreplicate.errors import BadInput

P = TrainParams(workers=1, max_episodes=60, stop="none", checkpoint_every=20)
SEEDS = [0, 1, 2]


def _files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name != "timing.json"}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, bytes]:
    """The files of an uninterrupted run of P."""
    out = tmp_path_factory.mktemp("ref") / "run"
    reinforce.train(0.99, SEEDS, P, out)
    return _files(out)


def _interrupted(out: Path, at: int = 30, sig: int = signal.SIGINT) -> Path:
    """Run P into `out`, interrupt it at episode `at`, return its checkpoint path."""

    def stop(prog: shards.Progress) -> None:
        if prog.episode == at:
            signal.raise_signal(sig)

    with pytest.MonkeyPatch.context() as mp, pytest.raises(shards.Interrupted):
        mp.setattr(batch, "BLOCK_EPISODES", 1)  # a report after every episode
        reinforce.train(0.99, SEEDS, P, out, progress=stop)
    return checkpoints.checkpoint_path(out)


def _no_progress(prog: shards.Progress) -> None:
    raise AssertionError(f"trained an episode ({prog.episode}) although the run should have stopped before any work")


def _assert_one_line(exc: BaseException, *needles: str) -> None:
    msg = str(exc)
    assert "\n" not in msg, msg
    for needle in needles:
        assert needle in msg, (needle, msg)


# ------------------------------------------------------------------ item 1: no code from a checkpoint
class _Plant:
    """Unpickling this creates the marker file: what an attacker's __reduce__ would do."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _envelope(payload: bytes) -> bytes:
    """A well-formed checkpoint file around any payload (the checksum is no signature)."""
    return checkpoints.CHECKPOINT_MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload


@pytest.mark.parametrize("form", ["pickle", "torch.save", "in-envelope"])
def test_a_planted_pickle_is_never_run(tmp_path, form, reference):
    out, marker = tmp_path / "run", tmp_path / "pwned"
    ckpt = checkpoints.checkpoint_path(out)
    if form == "pickle":
        ckpt.write_bytes(pickle.dumps(_Plant(marker)))
    else:
        torch.save({"config": _Plant(marker)}, ckpt)
        if form == "in-envelope":  # passes the checksum: weights_only is what stops it
            ckpt.write_bytes(_envelope(ckpt.read_bytes()))
    try:
        reinforce.train(0.99, SEEDS, P, out, progress=_no_progress)
        error = None
    except Exception as exc:  # first of all: did loading run the planted code?
        error = exc
    assert not marker.exists(), "the checkpoint ran code"
    assert isinstance(error, BadInput), error
    _assert_one_line(error, f"checkpoint {ckpt} is corrupt", "--fresh")
    assert not out.exists() and ckpt.exists()  # nothing written, nothing deleted unasked
    reinforce.train(0.99, SEEDS, P, out, fresh=True)
    assert not marker.exists() and not ckpt.exists()
    assert _files(out) == reference


def test_checkpoint_blob_is_plain_data(tmp_path):
    ckpt = _interrupted(tmp_path / "run")
    data = ckpt.read_bytes()
    assert data.startswith(checkpoints.CHECKPOINT_MAGIC)
    blob = checkpoints.read_checkpoint(ckpt)  # torch.load(weights_only=True) inside
    assert blob["batch"]["episode"] == 30 and blob["config"]["seeds"] == SEEDS


# ------------------------------------------------------------------ item 6: integrity
def _flip_bit(data: bytes, at: int) -> bytes:
    return data[:at] + bytes([data[at] ^ 0x10]) + data[at + 1 :]


@pytest.mark.parametrize("damage", ["flipped bit", "truncated", "garbage", "header cut", "empty"])
def test_damaged_checkpoint_is_refused_in_one_line_and_fresh_starts_over(tmp_path, damage, reference):
    out = tmp_path / "run"
    ckpt = _interrupted(out)
    data = ckpt.read_bytes()
    damaged = {
        "flipped bit": lambda: _flip_bit(data, len(data) // 2),  # inside the tensors' bytes
        "truncated": lambda: data[: len(data) // 2],
        "garbage": lambda: os.urandom(4096),
        "header cut": lambda: data[:30],
        "empty": lambda: b"",
    }[damage]()
    ckpt.write_bytes(damaged)
    with pytest.raises(BadInput) as info:
        reinforce.train(0.99, SEEDS, P, out, progress=_no_progress)
    _assert_one_line(info.value, f"checkpoint {ckpt} is corrupt (", "rerun with --fresh to discard it and start over")
    assert ckpt.read_bytes() == damaged and not out.exists()
    reinforce.train(0.99, SEEDS, P, out, fresh=True)
    assert _files(out) == reference and not ckpt.exists()


def test_unreadable_checkpoint_names_the_file(tmp_path):
    out = tmp_path / "run"
    checkpoints.checkpoint_path(out).mkdir()  # exists, cannot be read as a file
    with pytest.raises(BadInput) as info:
        reinforce.train(0.99, SEEDS, P, out, progress=_no_progress)
    _assert_one_line(info.value, str(checkpoints.checkpoint_path(out)), "unreadable", "--fresh")


# ------------------------------------------------------------------ item 2: a checkpoint is deleted only when asked
def test_declined_resume_refuses_instead_of_deleting_the_checkpoint(tmp_path, reference):
    out = tmp_path / "run"
    ckpt = _interrupted(out)
    kept = ckpt.read_bytes()
    with pytest.raises(BadInput) as info:
        reinforce.train(0.99, SEEDS, P, out, resume=False, progress=_no_progress)
    _assert_one_line(info.value, "resuming was declined", str(ckpt), "--fresh")
    assert ckpt.read_bytes() == kept and not out.exists()
    reinforce.train(0.99, SEEDS, P, out)  # and it still resumes
    assert _files(out) == reference and not ckpt.exists()


def test_other_seeds_into_the_same_out_refuse_too(tmp_path):
    out = tmp_path / "run"
    ckpt = _interrupted(out)
    with pytest.raises(BadInput, match="another configuration"):
        reinforce.train(0.99, [0, 1], P, out, progress=_no_progress)
    assert checkpoints.read_checkpoint(ckpt)["config"]["seeds"] == SEEDS


def test_fresh_without_a_checkpoint_is_a_normal_run(tmp_path, reference):
    reinforce.train(0.99, SEEDS, P, tmp_path / "run", resume=False, fresh=True)
    assert _files(tmp_path / "run") == reference


# ------------------------------------------------------------------ item 10: OSError keeps the last good checkpoint
def test_failing_checkpoint_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch, reference):
    out = tmp_path / "run"
    ckpt = checkpoints.checkpoint_path(out)
    real, calls = checkpoints.write_bytes_atomic, []

    def full_disk(path, data, **kw):
        if Path(path) == ckpt:
            calls.append(path)
            if len(calls) == 2:  # the checkpoint at episode 40
                raise OSError(28, "No space left on device")
        return real(path, data, **kw)

    monkeypatch.setattr(checkpoints, "write_bytes_atomic", full_disk)
    with pytest.raises(OSError):
        reinforce.train(0.99, SEEDS, P, out)
    monkeypatch.undo()
    assert checkpoints.read_checkpoint(ckpt)["batch"]["episode"] == 20
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == [ckpt.name]
    reinforce.train(0.99, SEEDS, P, out)
    assert _files(out) == reference


def test_a_run_shorter_than_checkpoint_every_is_saved_before_its_outputs(tmp_path, monkeypatch):
    """If writing the outputs fails, the finished run is not lost: a rerun only writes them."""
    p = TrainParams(workers=1, max_episodes=30, stop="none")  # checkpoint_every 500: no periodic checkpoint
    reinforce.train(0.99, SEEDS, p, tmp_path / "ref")
    out, real, calls = tmp_path / "run", torchfile.dumps, []

    def failing_save(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError(5, "Input/output error")
        return real(*args, **kwargs)

    monkeypatch.setattr(torchfile, "dumps", failing_save)
    with pytest.raises(OSError):
        reinforce.train(0.99, SEEDS, p, out)
    monkeypatch.undo()
    assert checkpoints.checkpoint_path(out).exists() and not out.exists()
    reinforce.train(0.99, SEEDS, p, out, progress=_no_progress)  # nothing left to train
    assert _files(out) == _files(tmp_path / "ref") and not checkpoints.checkpoint_path(out).exists()


# ------------------------------------------------------------------ item 15: signals
def test_signals_module_imports_nothing_heavy():
    code = "import sys, cpreplicate.signals; print(sorted({'torch', 'numba', 'numpy'} & set(sys.modules)))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]"


def test_interrupt_flag_records_and_restores_handlers():
    from cpreplicate.signals import InterruptFlag

    before = signal.getsignal(signal.SIGTERM)
    with InterruptFlag() as flag:
        assert flag.signum is None
        signal.raise_signal(signal.SIGTERM)
        assert flag.signum == signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is before


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_before_training_saves_nothing(tmp_path, sig):
    from cpreplicate.signals import InterruptFlag

    out = tmp_path / "run"
    with InterruptFlag() as flag:
        signal.raise_signal(sig)
        with pytest.raises(shards.Interrupted) as info:
            reinforce.train(0.99, SEEDS, P, out, progress=_no_progress, interrupt=flag)
    assert info.value.signum == sig and info.value.exit_code == 128 + sig and info.value.checkpoint is None
    assert "\n" not in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_signal_before_training_leaves_an_existing_checkpoint_alone(tmp_path):
    from cpreplicate.signals import InterruptFlag

    out = tmp_path / "run"
    ckpt = _interrupted(out)
    kept = ckpt.read_bytes()
    for fresh in (False, True):  # not even --fresh discards it before work begins
        with InterruptFlag() as flag:
            signal.raise_signal(signal.SIGINT)
            with pytest.raises(shards.Interrupted):
                reinforce.train(0.99, SEEDS, P, out, progress=_no_progress, interrupt=flag, fresh=fresh)
        assert ckpt.read_bytes() == kept


def test_callers_flag_stops_a_run_and_stays_installed(tmp_path, reference, every_episode):
    from cpreplicate.signals import InterruptFlag

    out = tmp_path / "run"

    def term_at_30(prog: shards.Progress) -> None:
        if prog.episode == 30:
            signal.raise_signal(signal.SIGTERM)

    with InterruptFlag() as flag:
        with pytest.raises(shards.Interrupted) as info:
            reinforce.train(0.99, SEEDS, P, out, progress=term_at_30, interrupt=flag)
        assert signal.getsignal(signal.SIGTERM) == flag._handle  # train() did not restore it under the caller
    assert info.value.signum == signal.SIGTERM and info.value.exit_code == 143 and info.value.episode == 30
    assert info.value.checkpoint == checkpoints.checkpoint_path(out)
    reinforce.train(0.99, SEEDS, P, out)
    assert _files(out) == reference


@pytest.mark.slow
def test_sigint_while_torch_imports_is_an_orderly_interrupt(tmp_path):
    """The CLI's order: flag first, then the heavy imports, then train(interrupt=flag)."""
    code = f"""
import os, signal, sys
from cpreplicate.signals import InterruptFlag
with InterruptFlag() as flag:
    os.kill(os.getpid(), signal.SIGINT)  # arrives while nothing of torch is loaded yet
    from cpreplicate.engine import batch, checkpoints, reinforce, shards
    from cpreplicate.dataio.config import TrainParams
    try:
        reinforce.train(1.0, [0], TrainParams(workers=1, max_episodes=5), {str(tmp_path / 'run')!r}, interrupt=flag)
    except shards.Interrupted as exc:
        print(exc, file=sys.stderr)
        sys.exit(exc.exit_code)
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 130, res.stderr
    assert res.stderr.strip().splitlines() == ["interrupted by signal 2 before training started; nothing was saved"]
    assert not (tmp_path / "run").exists()
