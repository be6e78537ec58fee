"""Executors: the files of one process whatever runs the shards (1 or 2 local workers, a
two-node Ray cluster), faults (a killed worker process, a killed Ray node) that cost only
that shard's episodes since its checkpoint, and bad input in one line."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cpreplicate.engine import executors as X
from cpreplicate.engine import checkpoints, reinforce
from cpreplicate.engine import shards as shards_module
from cpreplicate.cli import app
from cpreplicate.dataio.config import TrainParams
from cpreplicate.errors import BadInput

from conftest import assert_usage_error

# stop "gym" over 130 episodes: some learners solve and leave their shard, some run to the budget
P = TrainParams(max_episodes=130, stop="gym", checkpoint_every=10)
SEEDS = list(range(6))


def _files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name != "timing.json"}


@pytest.fixture(scope="module")
def one_process(tmp_path_factory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("one") / "run"
    stats: dict = {}
    reinforce.train(1.0, SEEDS, P.model_copy(update={"workers": 1}), out, stats=stats)
    assert stats["executor"] == "here" and stats["shards"] == 1
    return _files(out)


@pytest.fixture
def small_shards(monkeypatch):
    """Shards of one learner: more shards than workers, pulled from the queue."""
    monkeypatch.setattr(shards_module, "MIN_SHARD", 1)
    monkeypatch.setattr(shards_module, "SHARDS_PER_WORKER", 3)


def _our_workers() -> list[int]:
    """Pids of this process's local worker processes."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                comm = (d / "comm").read_bytes().strip()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == os.getpid() and comm == X.WORKER_NAME:
                pids.append(int(d.name))
    return pids


def test_plan_shards_balances_and_batches():
    p = TrainParams()
    assert shards_module.plan_shards(10, p, 1) == [10]  # one worker: the chunks of one process
    assert shards_module.plan_shards(10, p, 2) == [5, 5]  # few learners: one shard per worker
    assert shards_module.plan_shards(6, p, 2) == [3, 3]  # below 2 MIN_SHARD: one shard per worker
    assert shards_module.plan_shards(20, p, 2) == [5] * 4  # never below MIN_SHARD while every worker has one
    assert shards_module.plan_shards(100, p, 2) == [13] * 7 + [9]  # SHARDS_PER_WORKER shards per worker
    assert shards_module.plan_shards(2_000, p, 2) == [250] * 8  # SHARDS_PER_WORKER shards per worker
    cap = shards_module.MEMORY_BUDGET // 2 // shards_module.bytes_per_learner(p)  # each of the 2 workers holds a shard at once
    assert max(shards_module.plan_shards(10_000, p, 2)) == cap < 1250
    assert sum(shards_module.plan_shards(9_999, p, 7)) == 9_999
    assert shards_module.plan_shards(10_000, p, 80, per_machine=1) == [32] * 312 + [16]  # a cluster: SHARDS_PER_WORKER per worker
    big = TrainParams(max_episodes=10**7)  # memory: each of W workers holds a shard at once
    assert max(shards_module.plan_shards(1000, big, 4)) * shards_module.bytes_per_learner(big) <= shards_module.MEMORY_BUDGET // 4


@pytest.mark.skipif(X.available_cores() < 2, reason="needs 2 cores for the default worker count")
def test_a_run_left_to_the_machine_splits_only_where_the_cost_model_says_it_gains(tmp_path):
    """workers: null (the default) is the machine's cores, unless the run is too small for a
    split to pay a worker's start; an explicit worker count is honoured whatever the size."""
    small = TrainParams(max_episodes=shards_module.SPLIT_MIN // 4 - 1)  # 4 learners: just below SPLIT_MIN learner-episodes
    assert not shards_module.worth_splitting(4, small) and shards_module.worth_splitting(4, small.model_copy(update={"max_episodes": shards_module.SPLIT_MIN}))
    assert not shards_module.worth_splitting(1, TrainParams())
    tiny = TrainParams(max_episodes=30, stop="none")
    for workers, executor in ((None, "here"), (2, "local")):
        stats: dict = {}
        reinforce.train(1.0, [0, 1, 2, 3], tiny.model_copy(update={"workers": workers}), tmp_path / f"w{workers}", stats=stats)
        assert stats["executor"] == executor, stats
    stats = {}
    reinforce.train(1.0, list(range(10)), TrainParams(max_episodes=shards_module.SPLIT_MIN // 10 + 1, stop="gym"), tmp_path / "big", stats=stats)
    assert stats["executor"] == "local" and stats["workers"] == 2, stats


def test_two_local_workers_write_the_files_of_one_process(tmp_path, one_process, small_shards):
    stats: dict = {}
    reinforce.train(1.0, SEEDS, P.model_copy(update={"workers": 2}), tmp_path / "run", stats=stats)
    assert stats["executor"] == "local" and stats["workers"] == 2 and stats["shards"] == 6
    assert _files(tmp_path / "run") == one_process
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no checkpoint, no shard directory left


_TWO_DONE_AT_ONCE = """
import multiprocessing.connection as mc, sys, time
from pathlib import Path
from cpreplicate.dataio.config import TrainParams
from cpreplicate.engine import reinforce, shards
shards.MIN_SHARD, shards.SHARDS_PER_WORKER = 1, 3  # 3 learners: 3 shards of one, for 2 workers
real = mc.wait
def late(objects, timeout=None):  # the driver looks late: both workers' shards of one round end before it does
    time.sleep(0.5)
    return real(objects, timeout)
mc.wait = late
out, stats = Path(sys.argv[1]), {}
reinforce.train(1.0, [0, 1, 2], TrainParams(max_episodes=20, stop="none", workers=2), out, stats=stats)
assert stats["executor"] == "local" and stats["shards"] == 3, stats
"""


@pytest.mark.slow
def test_a_worker_left_without_a_shard_is_told_to_end(tmp_path):
    """Both workers report their shard done in one round of the driver's loop, with one
    shard left: one worker takes it, and the other is told to end, so the run ends (it
    waited for that worker forever before) with the files of one process."""
    import subprocess

    proc = subprocess.run([sys.executable, "-c", _TWO_DONE_AT_ONCE, str(tmp_path / "two")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    reinforce.train(1.0, [0, 1, 2], TrainParams(max_episodes=20, stop="none", workers=1), tmp_path / "one")
    assert _files(tmp_path / "two") == _files(tmp_path / "one")


@pytest.mark.slow
def test_killed_worker_loses_only_its_shard_since_its_checkpoint(tmp_path, slow_episodes):
    # stop "none" and slow episodes: both shards are still under way long after their first
    # checkpoints, however fast this machine trains
    p = P.model_copy(update={"max_episodes": 1500, "stop": "none"})
    reinforce.train(1.0, SEEDS, p.model_copy(update={"workers": 1}), tmp_path / "one")
    killed: list[int] = []
    shards = checkpoints.shard_dir(tmp_path / "run")

    def kill_one(prog: shards_module.Progress) -> None:  # once both shards have saved a checkpoint, well before their end
        if not killed and len(list(shards.glob("shard-*.ckpt"))) == 2 and prog.episode < 1000:
            pid = _our_workers()[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    stats: dict = {}
    reinforce.train(1.0, SEEDS, p.model_copy(update={"workers": 2}), tmp_path / "run", progress=kill_one, stats=stats)
    assert killed and _files(tmp_path / "run") == _files(tmp_path / "one")
    starts = stats["starts"]  # shard -> the episodes it started at
    assert sorted(len(v) for v in starts.values()) == [1, 2], starts  # one shard re-submitted, once
    (again,) = [v for v in starts.values() if len(v) == 2]
    assert again[0] == 0 and again[1] >= 10  # from its last checkpoint, not from scratch


@pytest.mark.slow
def test_interrupted_sharded_run_resumes_in_one_process_to_the_same_files(tmp_path, slow_episodes):
    p = P.model_copy(update={"max_episodes": 400})  # slow episodes: shards surely stopped under way
    reinforce.train(1.0, SEEDS, p.model_copy(update={"workers": 1}), tmp_path / "one")
    out = tmp_path / "run"

    def stop(prog: shards_module.Progress) -> None:  # once a shard under way has saved a checkpoint
        if prog.episode >= 30 and list(checkpoints.shard_dir(out).glob("shard-*.ckpt")):
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(shards_module.Interrupted) as info:
        reinforce.train(1.0, SEEDS, p.model_copy(update={"workers": 2}), out, progress=stop)
    assert info.value.checkpoint == checkpoints.checkpoint_path(out) and not out.exists()
    assert checkpoints.read_checkpoint(checkpoints.checkpoint_path(out))["plan"] == [3, 3]
    assert list(checkpoints.shard_dir(out).glob("shard-*.ckpt"))  # the shards under way saved their own
    # a run resumed under another executor (here: one process) is the same run
    reinforce.train(1.0, SEEDS, p.model_copy(update={"workers": 1}), out)
    assert _files(out) == _files(tmp_path / "one")
    assert not checkpoints.checkpoint_path(out).exists() and not checkpoints.shard_dir(out).exists()


_NO_TORCH = """
import sys
sys.modules["torch"] = None  # any import of torch now fails, in this process and in its forked workers
from pathlib import Path
from cpreplicate import TrainParams, train
from cpreplicate.engine import batch, checkpoints, reinforce
from cpreplicate.engine import shards as shards_module
written = []
real = checkpoints.write_checkpoint
checkpoints.write_checkpoint = lambda path, blob: (written.append(path), real(path, blob))
train(1.0, list(range(6)), TrainParams(max_episodes=40, stop="none", checkpoint_every=10, workers={workers}),
      Path({out!r}), stats=(stats := {{}}))
print(stats["executor"], len(written), [m for m in ("torch", "torch._C") if sys.modules.get(m) is not None])
"""


@pytest.mark.parametrize("workers, executor", [(1, "here"), (2, "local")])
def test_the_compiled_backend_trains_and_checkpoints_without_torch(tmp_path, workers, executor):
    """Importing torch costs ~2 s of a run's serial start-up, which forked workers inherit:
    the default backend, its checkpoints and its policy.pt files never import it. With torch
    made unimportable, the run (its workers too) must still write the files of one process."""
    import subprocess

    out = tmp_path / "run"
    code = _NO_TORCH.format(workers=workers, out=str(out))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    ran, saves, loaded = res.stdout.split(maxsplit=2)
    assert ran == executor and int(saves) > 0 and loaded.strip() == "[]"  # it did write checkpoints
    ref = tmp_path / "ref"  # trained here, where torch is loaded (by the tests)
    reinforce.train(1.0, list(range(6)), TrainParams(max_episodes=40, stop="none", checkpoint_every=10, workers=1), ref)
    assert _files(out) == _files(ref)


_RESUME_NO_TORCH = """
import signal, sys, time
sys.modules["torch"] = None
from pathlib import Path
from cpreplicate import TrainParams
from cpreplicate.engine import batch, checkpoints, reinforce
from cpreplicate.engine import shards as shards_module
batch.BLOCK_EPISODES = 1  # a report after every episode
advance = batch.Batch.advance
batch.Batch.advance = lambda self, p: (time.sleep(0.02), advance(self, p))  # slow enough to interrupt mid-run
p = TrainParams(max_episodes=40, stop="none", checkpoint_every=10, workers={workers})
out, sent = Path({out!r}), []

def stop(prog):
    if prog.episode >= 15 and not sent:
        sent.append(signal.raise_signal(signal.SIGINT))

try:
    reinforce.train(1.0, list(range(6)), p, out, progress=stop)
    raise SystemExit("not interrupted")
except shards_module.Interrupted as exc:
    assert exc.checkpoint is not None and checkpoints.checkpoint_path(out).exists()
resumed = []
reinforce.train(1.0, list(range(6)), p, out, progress=lambda prog: resumed.append(prog.resumed))  # reads them back
print(max(r or 0 for r in resumed), [m for m in ("torch", "torch._C") if sys.modules.get(m) is not None])
"""


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
@pytest.mark.parametrize("workers", [1, 2])
def test_an_interrupted_run_resumes_without_torch(tmp_path, workers):
    """Resuming reads the checkpoints (the run's, and the shards' in the workers) with
    torchfile.loads: torch stays unloaded, and the files are an uninterrupted run's."""
    import subprocess

    out = tmp_path / "run"
    res = subprocess.run([sys.executable, "-c", _RESUME_NO_TORCH.format(workers=workers, out=str(out))],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    resumed_at, loaded = res.stdout.split(maxsplit=1)
    assert int(resumed_at) >= 10 and loaded.strip() == "[]"  # it resumed from a checkpoint, not afresh
    ref = tmp_path / "ref"
    reinforce.train(1.0, list(range(6)), TrainParams(max_episodes=40, stop="none", checkpoint_every=10, workers=1), ref)
    assert _files(out) == _files(ref)


def test_the_train_command_runs_without_torch(tmp_path):
    """`cpreplicate train` itself (its option parsing, progress lines and summary) with torch
    unimportable, two workers."""
    import subprocess

    code = ("import runpy, sys; sys.modules['torch'] = None; "
            f"sys.argv = ['cpreplicate', 'train', '--gamma', '1.0', '--seeds', '0-5', '--max-episodes', '40', "
            f"'--stop', 'none', '--workers', '2', '--out', {str(tmp_path / 'run')!r}]; "
            "runpy.run_module('cpreplicate', run_name='__main__')")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "wrote" in res.stdout and (tmp_path / "run" / "seed-5" / "policy.pt").is_file()


def test_leftover_shards_without_their_run_checkpoint_are_refused(tmp_path):
    out = tmp_path / "run"
    checkpoints.shard_dir(out).mkdir()
    (checkpoints.shard_dir(out) / "shard-0.ckpt").write_bytes(b"x")
    with pytest.raises(BadInput, match="shard checkpoints") as info:
        reinforce.train(1.0, [0], P.model_copy(update={"workers": 1}), out)
    assert "--fresh" in str(info.value) and "\n" not in str(info.value) and not out.exists()
    reinforce.train(1.0, [0], P.model_copy(update={"workers": 1, "max_episodes": 3}), out, fresh=True)
    assert not checkpoints.shard_dir(out).exists()


def test_executor_and_workers_are_not_part_of_the_results(tmp_path):
    reinforce.train(1.0, [0], TrainParams(max_episodes=3, workers=1), tmp_path / "run")
    text = (tmp_path / "run" / "summary.json").read_text()
    assert '"executor"' not in text and '"workers"' not in text
    assert checkpoints.config_key(1.0, [0], TrainParams(executor="ray", workers=7)) == checkpoints.config_key(1.0, [0], TrainParams())


def test_local_default_uses_every_available_core_and_one_process_on_one_core(monkeypatch):
    monkeypatch.setattr(X, "available_cores", lambda: 1)
    with X.open_executor(TrainParams()) as ex:
        assert ex.workers == 1 and ex.in_process([0, 1, 2])
    monkeypatch.setattr(X, "available_cores", lambda: 4)
    with X.open_executor(TrainParams(threads=2)) as ex:
        assert ex.workers == 2 and not ex.in_process([0, 1])


# ------------------------------------------------------------------ bad input: one line, exit 2, nothing written
runner = CliRunner()


@pytest.mark.parametrize("args, needles", [
    (["--workers", "0"], ["--workers", "greater than or equal to 1"]),
    (["--executor", "spark"], ["--executor", "local", "ray"]),
    (["--workers", "two"], ["two", "not an integer"]),
])  # fmt: skip
def test_bad_executor_options_are_one_line(tmp_path, args, needles):
    result = runner.invoke(app, ["train", "--gamma", "1.0", "--seed", "0", "--out", str(tmp_path / "run"), *args])
    assert_usage_error(result, *needles)
    assert list(tmp_path.iterdir()) == []


def test_bad_executor_in_params_yaml_is_one_line(tmp_path):
    (tmp_path / "params.yaml").write_text("train:\n  workers: 0\n")
    result = runner.invoke(app, ["train", "--gamma", "1.0", "--params", str(tmp_path / "params.yaml"), "--out", str(tmp_path / "run")])
    assert_usage_error(result, "train.workers")


def test_ray_not_installed_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    result = runner.invoke(app, ["train", "--gamma", "1.0", "--seed", "0", "--executor", "ray", "--out", str(tmp_path / "run")])
    assert_usage_error(result, "Ray", "not installed", "pip install 'cpreplicate[cluster]'", "--executor local")
    assert list(tmp_path.iterdir()) == []


def test_unreachable_ray_address_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:9")  # discard port: nothing listens
    result = runner.invoke(app, ["train", "--gamma", "1.0", "--seed", "0", "--executor", "ray", "--out", str(tmp_path / "run")])
    assert_usage_error(result, "RAY_ADDRESS=127.0.0.1:9", "unreachable", "ray start --head")
    assert list(tmp_path.iterdir()) == []
