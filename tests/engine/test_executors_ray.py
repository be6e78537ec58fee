"""The Ray executor on a two-node `ray.cluster_utils.Cluster` (standing for a real cluster):
the files of one process, and a killed node that costs only its shard's episodes since
that shard's checkpoint (Ray retries the task; the checkpoints live on the driver's node)."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cpreplicate.engine import executors
from cpreplicate.engine import checkpoints, reinforce
from cpreplicate.engine import shards as shards_module
from cpreplicate.dataio.config import TrainParams

ray = pytest.importorskip("ray")
from ray import cloudpickle  # noqa: E402 - after importorskip: the module is skipped without Ray

P = TrainParams(max_episodes=130, stop="gym", checkpoint_every=10, executor="ray", workers=2)  # a split, however small
SEEDS = list(range(4))


def _files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name != "timing.json"}


@pytest.fixture(scope="module")
def one_process(tmp_path_factory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("one") / "run"
    reinforce.train(1.0, SEEDS, P.model_copy(update={"executor": "local", "workers": 1}), out)
    return _files(out)


@pytest.mark.slow
def test_two_ray_nodes_write_the_files_of_one_process(tmp_path, on_ray_cluster, one_process):
    stats: dict = {}
    reinforce.train(1.0, SEEDS, P, tmp_path / "run", stats=stats)
    assert stats["executor"] == "ray" and stats["workers"] == 2 and stats["shards"] == 2
    assert _files(tmp_path / "run") == one_process
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert not ray.is_initialized()  # the run connected, and disconnected


class _HoldingStore(executors.ShardStore):
    """The shard store, holding each shard at its second checkpoint until a shard has
    restarted (the kill's retry), at most `HOLD` s: the first checkpoint is saved and
    reported, so the driver sees both shards' files and kills a node while both shards are
    surely under way, however fast this machine trains. Pickled by value (see below), so
    the Ray workers need not import this test module."""

    HOLD = 60.0

    async def save(self, k: int, data: bytes) -> bool:  # an async actor: the other calls still run meanwhile
        import asyncio

        stop = super().save(k, data)
        saved = getattr(self, "saved", set())
        if k in saved:  # its second checkpoint or later
            deadline = time.monotonic() + self.HOLD
            while len(self.starts) <= 2 and time.monotonic() < deadline:  # 2 starts: no retry yet
                await asyncio.sleep(0.05)
        self.saved = saved | {k}
        return stop


@pytest.mark.slow
def test_killed_ray_node_loses_only_its_shard_since_its_checkpoint(tmp_path, on_ray_cluster, monkeypatch):
    p = P.model_copy(update={"max_episodes": 400, "checkpoint_every": 5})
    reinforce.train(1.0, SEEDS, p.model_copy(update={"executor": "local", "workers": 1}), tmp_path / "one")
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    monkeypatch.setattr(executors, "ShardStore", _HoldingStore)
    cluster = on_ray_cluster
    (worker_node,) = [n for n in cluster.worker_nodes]
    shards = checkpoints.shard_dir(tmp_path / "run")
    killed: list[bool] = []

    def kill_node(prog: shards_module.Progress) -> None:  # once both shards have saved a checkpoint
        if not killed and len(list(shards.glob("shard-*.ckpt"))) == 2:
            cluster.remove_node(worker_node, allow_graceful=False)
            killed.append(True)
            cluster.add_node(num_cpus=1)  # a node to retry on (and for later tests)

    stats: dict = {}
    started = time.perf_counter()
    try:
        reinforce.train(1.0, SEEDS, p, tmp_path / "run", progress=kill_node, stats=stats)
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert killed, f"no node was killed ({time.perf_counter() - started:.0f} s)"
    assert _files(tmp_path / "run") == _files(tmp_path / "one")
    starts = stats["starts"]  # shard -> the episodes it (re)started at
    assert sorted(len(v) for v in starts.values()) == [1, 2], starts
    (again,) = [v for v in starts.values() if len(v) == 2]
    assert again[0] == 0 and again[1] >= 5  # Ray's retry resumed from the shard's checkpoint


# --- issue 19: an address that accepts TCP but is not Ray ----------------------------------------
CLI = str(Path(sys.executable).parent / "cpreplicate")
TRAIN = [CLI, "train", "--gamma", "0.9", "--seed", "0", "--max-episodes", "3", "--executor", "ray"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_an_address_that_is_not_ray_fails_within_30_s_in_one_line(tmp_path):
    port = _free_port()
    server = subprocess.Popen([sys.executable, "-m", "http.server", str(port), "--bind", "127.0.0.1"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=1):
                break
            time.sleep(0.1)
        started = time.monotonic()
        proc = subprocess.run([*TRAIN, "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=90,
                              env={**os.environ, "RAY_ADDRESS": f"127.0.0.1:{port}"})
        elapsed = time.monotonic() - started
    finally:
        server.kill()
        server.wait()
    assert proc.returncode == 2, proc.stderr
    [line] = proc.stderr.strip().splitlines()
    assert f"RAY_ADDRESS=127.0.0.1:{port}" in line and "not a Ray cluster" in line
    assert elapsed < 30 and not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_signal_while_connecting_ends_the_command(tmp_path):
    """A server that accepts and never answers: Ctrl-C during the wait exits 130 at once."""
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        listener.settimeout(60)
        port = listener.getsockname()[1]
        proc = subprocess.Popen([*TRAIN, "--out", str(tmp_path / "run")], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env={**os.environ, "RAY_ADDRESS": f"127.0.0.1:{port}"})
        conn, _ = listener.accept()  # the command is connecting
        with conn:
            proc.send_signal(signal.SIGINT)
            started = time.monotonic()
            _, err = proc.communicate(timeout=30)
            elapsed = time.monotonic() - started
    assert proc.returncode == 130, err
    assert "while connecting to RAY_ADDRESS" in err and "Traceback" not in err and elapsed < 3
