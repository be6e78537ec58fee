"""Issue 19: a command deletes or replaces only what it wrote, reads only its own regular
files, holds a lock on its output, cleans up its own leftovers, and names the path of every
OSError."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import resource
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cpreplicate.dataio import files
from cpreplicate.engine import checkpoints, reinforce
from cpreplicate.cli import app
from cpreplicate.dataio.config import TrainParams
from cpreplicate.errors import BadInput

from conftest import assert_usage_error

runner = CliRunner()
CLI = str(Path(sys.executable).parent / "cpreplicate")
QUICK = ["--max-episodes", "3", "--workers", "1"]
P = TrainParams(workers=1, max_episodes=3, stop="none")


def run(*args: str):
    return runner.invoke(app, list(args))


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@contextlib.contextmanager
def _within(seconds: int):
    """A TimeoutError instead of a hang (a blocking open() of a FIFO)."""

    def late(signum, frame):
        raise TimeoutError(f"still blocked after {seconds} s")

    old = signal.signal(signal.SIGALRM, late)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _no_progress(prog) -> None:
    raise AssertionError("trained although the output should have been refused before any work")


# --- 1. an output directory is replaced only when it is the stage's own ---------------------
@pytest.mark.parametrize("cmd", [["train", "--gamma", "0.9", "--seed", "0", *QUICK],
                                 ["baseline", "--controller", "lqr", "--trials", "2"]])
def test_a_directory_of_someone_elses_files_is_refused_before_any_work(cmd, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "victim" / "sub").mkdir(parents=True)
    (tmp_path / "victim" / "thesis.txt").write_text("precious\n")
    before = _tree(tmp_path)
    assert_usage_error(run(*cmd, "--out", "victim"), "--out victim", "holds files", "give a new or empty directory")
    assert _tree(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["victim"]


def test_a_parent_of_other_outputs_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run("train", "--gamma", "0.9", "--seed", "0", *QUICK).exit_code == 0  # data/train/gamma-0.9
    before = _tree(tmp_path)
    assert_usage_error(run("train", "--gamma", "0.5", "--seed", "0", *QUICK, "--out", "data/train"),
                       "--out data/train", "a training run (summary.json)")
    assert_usage_error(run("baseline", "--controller", "lqr", "--trials", "2", "--out", "data"), "--out data")
    Path("data/leader/ppo").mkdir(parents=True)  # another stage's output: its summary has no train params
    Path("data/leader/ppo/summary.json").write_text('{"algorithm": "ppo", "gamma": 0.99}\n')
    before = _tree(tmp_path)
    assert_usage_error(run("train", "--gamma", "0.5", "--seed", "0", *QUICK, "--out", "data/leader/ppo"),
                       "--out data/leader/ppo", "holds files that are not a training run")
    assert _tree(tmp_path) == before


def test_the_stages_own_directory_or_an_empty_one_is_replaced(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("empty").mkdir()
    assert run("baseline", "--controller", "lqr", "--trials", "2", "--out", "empty").exit_code == 0
    r = run("baseline", "--controller", "lqr", "--trials", "3", "--out", "empty")  # its own: replaced
    assert r.exit_code == 0, r.output
    assert json.loads(Path("empty/metrics.json").read_text())["trials"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty"]  # no lock, staging or .old left


@pytest.mark.parametrize("where", [".", "repo", "mount", "link"])
def test_the_working_directory_a_repository_root_a_mount_point_or_a_symlink_is_refused(where, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if where == "repo":
        (tmp_path / "repo" / ".git").mkdir(parents=True)
        (tmp_path / "repo" / "summary.json").write_text('{"params": {}}\n')  # even with a marker
    elif where == "mount":
        if not os.path.ismount("/dev/shm"):
            pytest.skip("no /dev/shm mount here")
        where = "/dev/shm"
    elif where == "link":
        (tmp_path / "target").mkdir()
        (tmp_path / "link").symlink_to("target")
    Path("summary.json").write_text('{"params": {}}\n')
    before = _tree(tmp_path)
    why = {".": "working directory", "repo": "repository root", "/dev/shm": "mount point", "link": "symlink"}[where]
    assert_usage_error(run("train", "--gamma", "0.9", "--seed", "0", *QUICK, "--out", where), f"--out {where}", why)
    assert _tree(tmp_path) == before


def test_leader_sensitivity_and_figures_refuse_a_foreign_directory(tmp_path, monkeypatch):
    from cpreplicate.stages import leader as L
    from cpreplicate.stages import sensitivity as SE
    from cpreplicate.dataio.config import Params
    from cpreplicate.stages.leader import run_leader
    from cpreplicate.stages.sensitivity import run_study

    def work(*args, **kwargs):
        raise AssertionError("the stage began its work before refusing its output")

    monkeypatch.setattr(L, "run_jobs", work)
    monkeypatch.setattr(SE, "run_pilot", work)
    monkeypatch.chdir(tmp_path)
    Path("data/train").mkdir(parents=True)
    Path("data/notes.txt").write_text("mine\n")
    before = _tree(tmp_path)
    with pytest.raises(BadInput, match=r"--out data holds files .*leader stage's output"):
        run_leader(Params(), Path("data"))
    with pytest.raises(BadInput, match=r"--out data holds files .*sensitivity study"):
        run_study(Params(), Path("data"), {}, None, 0.95)
    assert_usage_error(run("figures", "--out-dir", "data"), "--out-dir data", "figures directory (manifest.json)")
    assert _tree(tmp_path) == before and not any(p.name.endswith(".lock") for p in tmp_path.rglob("*"))


def test_a_failed_rename_leaves_no_old_directory(tmp_path, monkeypatch):
    """`--out` at a busy directory used to leak a ..XXXX.old/ on each try."""
    (tmp_path / "dst").mkdir()
    (tmp_path / "src").mkdir()
    real = os.rename

    def busy(a, b):
        if Path(a).name == "dst":
            raise OSError(errno.EBUSY, "Device or resource busy", a)
        return real(a, b)

    monkeypatch.setattr(files.os, "rename", busy)
    with pytest.raises(OSError):
        files.replace_dir(tmp_path / "src", tmp_path / "dst")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dst", "src"]


# --- 2. a file output goes over a regular file or to a new path only -------------------------
@pytest.mark.parametrize("kind", ["fifo", "symlink", "device"])
def test_a_file_output_is_never_a_fifo_symlink_or_device(kind, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    target = tmp_path / "target.json"
    target.write_text("keep\n")
    if kind == "fifo":
        os.mkfifo("out.json")
    elif kind == "symlink":
        Path("out.json").symlink_to(target)
    else:
        Path("out.json").symlink_to("/dev/null")  # a symlink at a device: refused as a symlink
    why = "a device, FIFO or socket" if kind == "fifo" else "a symlink"
    assert_usage_error(run("evaluate", "--policy", "missing.pt", "--out", "out.json"), "--out out.json", why)
    with pytest.raises(BadInput, match=why):
        files.write_json_atomic("out.json", {"a": 1})
    assert (stat.S_ISFIFO if kind == "fifo" else stat.S_ISLNK)(os.lstat("out.json").st_mode)  # left as it was
    assert target.read_text() == "keep\n" and sorted(os.listdir(tmp_path)) == ["out.json", "target.json"]


def test_an_existing_regular_file_output_is_replaced(tmp_path):
    path = tmp_path / "out.json"
    path.write_text("old\n")
    files.check_output_file(path)
    files.write_json_atomic(path, {"a": 1})
    assert json.loads(path.read_text()) == {"a": 1}


# --- 3. what the code reads on its own: regular files in real directories, bounded ------------
@pytest.mark.slow
def test_a_fifo_at_the_checkpoint_path_is_refused_at_once(tmp_path):
    os.mkfifo(tmp_path / ".run.ckpt")
    started = time.monotonic()
    proc = subprocess.run([CLI, "train", "--gamma", "0.9", "--seed", "0", *QUICK, "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert f"{tmp_path}/.run.ckpt" in proc.stderr and "not a regular file" in proc.stderr
    assert time.monotonic() - started < 60


def _memory_bound() -> None:  # a child that reads without bound fails instead of taking the machine
    resource.setrlimit(resource.RLIMIT_AS, (8 << 30, 8 << 30))


@pytest.mark.slow
def test_a_checkpoint_symlink_to_dev_zero_or_an_oversized_one_is_refused(tmp_path, monkeypatch):
    ckpt = checkpoints.checkpoint_path(tmp_path / "run")
    ckpt.symlink_to("/dev/zero")
    proc = subprocess.run([CLI, "train", "--gamma", "0.9", "--seed", "0", *QUICK, "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=120, preexec_fn=_memory_bound)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert ".run.ckpt is corrupt (unreadable: a symbolic link" in proc.stderr
    ckpt.unlink()
    ckpt.write_bytes(checkpoints.CHECKPOINT_MAGIC + b"0" * 2000)
    monkeypatch.setattr(checkpoints, "CHECKPOINT_LIMIT", 1000)
    with pytest.raises(BadInput, match=r"unreadable: larger than 1000 bytes"):
        reinforce.train(0.9, [0], P, tmp_path / "run", progress=_no_progress)


def test_fresh_never_deletes_through_a_shard_directory_symlink(tmp_path):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "shard-0.ckpt").write_text("someone else's\n")
    checkpoints.shard_dir(tmp_path / "run").symlink_to(victim)
    with pytest.raises(BadInput, match=r"shard checkpoint directory .*\.run\.shards\.ckpt is not a directory this"):
        reinforce.train(0.9, [0], P, tmp_path / "run", fresh=True, progress=_no_progress)
    assert (victim / "shard-0.ckpt").read_text() == "someone else's\n"


# --- 4. a lock on the output ------------------------------------------------------------------
@pytest.mark.parametrize("cmd", [["train", "--gamma", "0.9", "--seed", "0", *QUICK],
                                 ["baseline", "--controller", "lqr", "--trials", "2"]])
def test_a_second_command_on_a_locked_output_refuses(cmd, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fd = os.open(tmp_path / ".out.lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # another command at work on `out`
        assert_usage_error(run(*cmd, "--out", "out"), "--out out is in use by another cpreplicate command")
        assert not Path("out").exists()
    finally:
        os.close(fd)
    os.unlink(tmp_path / ".out.lock")
    assert run(*cmd, "--out", "out").exit_code == 0
    assert sorted(os.listdir(tmp_path)) == ["out"]  # the lock went with the run


def test_a_command_refused_after_its_lock_leaves_no_directory_it_made(tmp_path, monkeypatch):
    """An unreachable RAY_ADDRESS is refused once the output is locked: the lock's new parent
    directories went with it (they used to stay behind, empty)."""
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")
    monkeypatch.chdir(tmp_path)
    Path("mine").mkdir()
    result = run("train", "--gamma", "0.9", "--seed", "0", *QUICK, "--executor", "ray", "--out", "mine/new/deep/run")
    assert_usage_error(result, "RAY_ADDRESS=127.0.0.1:1 is unreachable")
    assert sorted(os.listdir(tmp_path)) == ["mine"] and os.listdir("mine") == []  # its own directory stays
    with files.output_lock(tmp_path / "a" / "b" / "out"):
        (tmp_path / "a" / "b" / "out").mkdir()  # an output written: its directories stay
    assert (tmp_path / "a" / "b" / "out").is_dir() and not (tmp_path / "a" / "b" / ".out.lock").exists()


def test_the_lock_is_exclusive_across_processes(tmp_path):
    code = ("import sys, time; from cpreplicate.dataio.files import output_lock\n"
            "with output_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(30)\n")
    holder = subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "out")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(BadInput, match="in use by another cpreplicate command"):
            with files.output_lock(tmp_path / "out"):
                pass
    finally:
        holder.kill()
        holder.wait()
    with files.output_lock(tmp_path / "out"):  # a killed holder's lock is free
        pass


# --- 5. a killed run's leftovers of the stage's own naming go on the next run ----------------
def test_leftover_temporaries_of_the_stages_own_names_are_removed(tmp_path):
    own = [".run.abcd_123.tmp", ".run.x1y2z3w4.old", "..run.ckpt.0a1b2c3d.tmp"]
    foreign = [".run.mine.tmp", ".other.abcd1234.tmp", "..run.ckpt.tmp", "notes.abcd1234.tmp"]
    for name in own[:2]:
        (tmp_path / name / "x").mkdir(parents=True)
        (tmp_path / name / "x" / "policy.pt").write_text("stale\n")
    for name in own[2:] + foreign:
        (tmp_path / name).write_text("x\n")
    reinforce.train(0.9, [0], P, tmp_path / "run")
    assert sorted(os.listdir(tmp_path)) == sorted([*foreign, "run"])


# --- 6. the leader stage's kept runs carry a SHA-256 ------------------------------------------
def test_an_edited_kept_leader_run_is_refused(tmp_path):
    from cpreplicate.dataio.config import Params
    from cpreplicate.stages.leader import RunResult, keep_result, kept_result, plan

    job = plan(Params())[0][0]
    result = RunResult(job.config, job.seed, steps=[10, 20], elapsed=[0.1, 0.3], stopped="budget",
                       train_seconds=0.3, eval_returns=[50, 60, 70], eval_seconds=0.1)
    work = tmp_path / ".leader.ckpt"
    keep_result(work, job, result)
    assert kept_result(work, job) == result
    path = next(work.iterdir())
    blob = json.loads(path.read_text())
    blob["result"]["eval_returns"][0] = 200
    path.write_text(json.dumps(blob, indent=2, sort_keys=True) + "\n")
    with pytest.raises(BadInput, match=rf"{path}: checksum mismatch.*--fresh"):
        kept_result(work, job)
    path.unlink()
    os.mkfifo(path)  # a FIFO there neither hangs nor is reused
    with pytest.raises(BadInput, match=rf"{path}: not a finished leader run"), _within(10):
        kept_result(work, job)


# --- 9. every OSError names its path ----------------------------------------------------------
def test_enospc_names_the_path(tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    monkeypatch.setattr(files, "_SYNCFS", None)
    r = run("baseline", "--controller", "lqr", "--trials", "1", "--out", str(tmp_path / "b"))
    assert r.exit_code == 1
    [line] = r.stderr.strip().splitlines()
    assert line.startswith(f"Error: {tmp_path}/") and line.endswith(": No space left on device"), line
    assert "output:" not in line
    assert list(tmp_path.iterdir()) == []


def test_a_failed_figures_run_leaves_no_empty_out_dir(make_data, tmp_path, monkeypatch):
    from cpreplicate.stages import figures as FG

    data = make_data()
    monkeypatch.chdir(tmp_path)
    Path("params.yaml").write_text("train:\n  gammas: [1.0, 0.5, 0.1]\n")

    def full(path, data):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(FG, "write_bytes_atomic", full)
    r = run("figures", "--data-dir", str(data), "--out-dir", str(tmp_path / "figs"), "--allow-partial")
    assert r.exit_code == 1 and "No space left on device" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "params.yaml"]  # no figs/, no lock


def test_a_directory_dvc_emptied_is_replaced(tmp_path):
    """`dvc repro` removes a stage's outputs before rerunning it and leaves its .gitignore
    in data/baseline/NAME/: the stage must take that directory (the pipeline failed on it)."""
    out = tmp_path / "paper"
    out.mkdir()
    (out / ".gitignore").write_text("/returns.csv\n")
    files.check_replaceable_dir(out, files.BASELINE_RUN)
    (out / "thesis.txt").write_text("precious")
    with pytest.raises(BadInput, match="not a baseline run"):
        files.check_replaceable_dir(out, files.BASELINE_RUN)


def test_a_replaced_directory_keeps_dvcs_gitignore(tmp_path):
    """DVC keeps a stage's outputs out of git with a .gitignore inside data/baseline/NAME/;
    replacing the directory dropped it, and `git add` then took the outputs into git."""
    out = tmp_path / "paper"
    out.mkdir()
    (out / ".gitignore").write_text("/returns.csv\n")
    (out / "returns.csv").write_text("old\n")
    with files.staged_dir(out) as tmp:
        (tmp / "returns.csv").write_text("new\n")
    assert sorted(p.name for p in out.iterdir()) == [".gitignore", "returns.csv"]
    assert (out / ".gitignore").read_text() == "/returns.csv\n" and (out / "returns.csv").read_text() == "new\n"


def test_reading_a_small_checkpoint_allocates_its_size_not_the_bound(tmp_path):
    """read_regular asked read() for limit + 1 bytes, which Python allocates up front: 4 GiB
    for a checkpoint of kilobytes, a MemoryError under the fuzz test's memory limit."""
    import resource

    path = tmp_path / "x.ckpt"
    path.write_bytes(b"x" * 1000)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    mapped = int(Path("/proc/self/statm").read_text().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    resource.setrlimit(resource.RLIMIT_AS, (mapped + (1 << 30), hard))
    try:
        assert files.read_regular(path, 4 << 30) == b"x" * 1000
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
