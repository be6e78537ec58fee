"""Where a run's shards of seeds train: this process, local worker processes, or Ray tasks.

A learner's run depends only on its seed and its settings (gamma among them): `reinforce` pins solo ==
batch bit for bit. So a run's seeds split into shards (`shards.plan_shards`, contiguous
ranges of the sorted seeds) that train anywhere, and their learners merge into exactly the
files one process writes. The executor and the worker count are not part of a run's
configuration (summary.json, the checkpoint's key): a run resumed elsewhere is the same run.

    local  worker processes on this machine's available cores (`train.workers` caps them);
           one process, no workers, when there is one core or one shard left
    ray    one Ray task per shard on the cluster RAY_ADDRESS names (`ray start --head`,
           `ray start --address=...`), or on a local Ray instance when it is unset

Faults. Each shard saves its own checkpoint (`checkpoints.shard_path`, beside the run's) every
`checkpoint_every` episodes; the run's checkpoint holds the plan and every finished shard's
learners. A worker process that dies is replaced and its shard re-submitted; a Ray task
whose worker or node dies is retried by Ray. Either resumes from the shard's checkpoint, so
a fault costs only that shard's episodes since it, and the files do not change. Ray tasks
write their checkpoints through an actor on the driver's node: the cluster needs no shared
file system.
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import hashlib
import importlib.util
import multiprocessing
import multiprocessing.connection
import os
import pickle
import signal
import socket
import sys
import time
from pathlib import Path

from cpreplicate.dataio.config import TrainParams
from cpreplicate.dataio.files import write_bytes_atomic
from cpreplicate.engine import checkpoints
from cpreplicate.engine.batch import Batch, Finished, unpack_finished, warm_kernels
from cpreplicate.engine.checkpoints import (
    checkpoint_bytes,
    corrupt,
    newest_state,
    parse_checkpoint,
    read_shard_bytes,
    SHARD_KEYS,
    shard_path,
)
from cpreplicate.engine.outputs import policy_files, versions
from cpreplicate.engine.raysession import ray_result, ray_session
from cpreplicate.engine.shards import Interrupted, keep_freed_memory, Progress, run_shard, RunJob, set_threads
from cpreplicate.engine.stops import SOLVED_STOPS
from cpreplicate.errors import BadInput
from cpreplicate.signals import die_with_parent

RETRIES = 3  # re-submissions of one shard after its worker died, before the run gives up
REPORT_SECONDS = 0.25  # a worker reports its progress at most this often

# The modules whose source a shard's arithmetic depends on (code_fingerprint)
ENGINE_SOURCES = ("cpreplicate.engine.reinforce", "cpreplicate.engine.streams", "cpreplicate.engine.rows",
                  "cpreplicate.engine.update", "cpreplicate.engine.stops", "cpreplicate.engine.batch",
                  "cpreplicate.engine.checkpoints", "cpreplicate.engine.shards", "cpreplicate.engine.outputs",
                  "cpreplicate.engine.compiled", "cpreplicate.engine.backprop",
                  "cpreplicate.task.physics", "cpreplicate.task.cartpole", "cpreplicate.dataio.config",
                  "cpreplicate.engine.executors", "cpreplicate.dataio.torchfile")


def available_cores() -> int:
    """Cores this process may run on (its affinity mask, which taskset and cgroup cpusets set)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def code_fingerprint() -> str:
    """What a shard's arithmetic depends on besides its inputs: the engine's source and the
    numeric packages' versions. A Ray worker checks it against the driver's."""
    h = hashlib.sha256()
    for mod in ENGINE_SOURCES:
        spec = importlib.util.find_spec(mod)
        assert spec is not None and spec.origin is not None, mod
        h.update(Path(spec.origin).read_bytes())
    h.update(repr(versions()).encode())
    return h.hexdigest()[:16]


# --------------------------------------------------------------------------------------
# The executors
# --------------------------------------------------------------------------------------
@contextlib.contextmanager
def open_executor(params: TrainParams, interrupt=None):
    """The executor `params` name, ready to run shards. BadInput (before any work) if it
    cannot be used: Ray not installed, RAY_ADDRESS unreachable or not Ray. `interrupt` (an
    InterruptFlag) is honoured while connecting."""
    if params.executor == "local":
        yield LocalExecutor(params.workers or max(1, available_cores() // params.threads))
    elif params.executor == "ray":
        with ray_session(interrupt) as ray:
            cpus = int(ray.cluster_resources().get("CPU", 1))
            yield RayExecutor(ray, params.workers or max(1, cpus // params.threads))
    else:  # TrainParams allows no other value
        raise BadInput(f"train.executor {params.executor!r} is unknown; use local or ray")


class _Sharded:
    """What the local and Ray executors share: the run checkpoint, progress, statistics."""

    name = ""

    def __init__(self, workers: int):
        self.workers = workers
        # shards in one machine's memory at once (shards.plan_shards): all of them for
        # local workers; a Ray task may have a node to itself, and Ray schedules by memory
        self.per_machine = workers if self.name == "local" else 1

    def in_process(self, todo: list[int]) -> bool:
        return False

    def run(self, job: RunJob, saved, states, finished, flag, progress, stats) -> list[Finished]:
        run = _Run(job, saved, states, finished, flag, progress)
        started = time.perf_counter()
        try:
            self._run(run)
        finally:
            if stats is not None:
                stats.update(executor=self.name, workers=min(self.workers, max(1, len(run.todo_at_start))),
                             shards=len(job.plan), wall=time.perf_counter() - started, busy=run.busy,
                             starts=dict(run.starts))
        return run.finished

    def _run(self, run: "_Run") -> None:  # pragma: no cover - abstract
        raise NotImplementedError


class _Run:
    """The driver's side of a sharded run: which shards are left, the run checkpoint, the
    progress of the shards under way."""

    def __init__(self, job: RunJob, saved, states, finished, flag, progress):
        self.job, self.finished, self.flag, self.progress = job, list(finished), flag, progress
        self.todo_at_start = job.todo(self.finished)
        # A state of the run checkpoint's own (trained in-process) moves to its shard file,
        # unless that holds one further along; then the run checkpoint holds no batch.
        if saved is not None and saved["batch"] is not None and saved["chunk"] in self.todo_at_start:
            k = saved["chunk"]
            if newest_state(saved["batch"], states.get(k)) is saved["batch"]:
                checkpoints.write_checkpoint(shard_path(job.sdir, k), job.shard_blob(k, saved["batch"]))
        self.save()  # the plan, before any shard starts: a resumed run keeps it
        self.live: dict[int, tuple] = {}  # shard -> (episode, active, solved, running sum, learners)
        self.busy: list[float] = []
        self.starts: dict[int, list[int]] = collections.defaultdict(list)  # shard -> episode it (re)started at

    def save(self) -> None:
        todo = self.job.todo(self.finished)
        self.job.save(self.finished, todo[0] if todo else len(self.job.plan))

    def done(self, k: int, packed: dict) -> None:
        new = unpack_finished(packed)
        for f in new:  # encoded now, while other shards train: the run's end then only writes
            f.files = policy_files(f)
        self.finished += new
        self.live.pop(k, None)
        self.save()
        shard_path(self.job.sdir, k).unlink(missing_ok=True)  # its learners are in the run checkpoint

    def report(self, k: int, prog: tuple) -> None:
        self.live[k] = prog
        if self.progress is None:
            return
        fin, live = self.finished, self.live.values()
        n = len(fin) + sum(p[4] for p in live)
        self.progress(Progress(
            episode=min(p[0] for p in live),
            max_episodes=self.job.params.max_episodes,
            active=sum(p[1] for p in live),
            solved=sum(f.stopped in SOLVED_STOPS for f in fin) + sum(p[2] for p in live),
            total=len(self.job.specs),
            recent_mean=(sum(f.running for f in fin) + sum(p[3] for p in live)) / n,
            chunk=len(self.job.plan) - len(self.job.todo(fin)),
            chunks=len(self.job.plan),
            resumed=min((self.starts[k][-1] for k in self.live if self.starts.get(k) and self.starts[k][-1] > 0),
                        default=None),
        ))

    def interrupted(self) -> Interrupted:
        ckpt = self.job.ckpt
        episode = min((p[0] for p in self.live.values()), default=0)
        return Interrupted(ckpt if ckpt.exists() else None, episode, self.flag.signum)


def _progress_of(k: int, batch: Batch) -> tuple:
    ours = batch.learners
    return (batch.episode, len(batch.active), sum(l.stopped in SOLVED_STOPS for l in ours),
            sum(l.running for l in ours), len(ours))


def _shard_state(job: RunJob, k: int, data: bytes | None) -> dict | None:
    """The batch state of shard k's checkpoint bytes (checked as the driver checks them)."""
    if data is None:
        return None
    path = shard_path(job.sdir, k)
    blob = parse_checkpoint(path, data, SHARD_KEYS)
    if blob["config"] != job.key or blob["shard"] != k or blob["learners"] != job.shard_blob(k, None)["learners"]:
        raise corrupt(path, "it is not a shard of the run checkpoint beside it")
    return blob["batch"]


# --------------------------------------------------------------------------------------
# local: worker processes
# --------------------------------------------------------------------------------------
class LocalExecutor(_Sharded):
    """Shards pulled from a queue by up to `workers` worker processes. Each is a fork of
    the driver (multiprocessing's fork start, as torch's DataLoader workers are on Linux),
    so it starts in milliseconds with the compiled kernels (and, for the torch and numpy
    backends, torch) loaded, where a fresh interpreter took seconds to import them: that
    start-up ate the gain of a second worker at the pipeline's sizes. It runs in a session of its own, so a terminal's Ctrl-C reaches only
    the driver, which stops the workers in order, and talks to the driver over its own
    socket, so one that dies takes no shared lock or queue with it."""

    name = "local"

    def in_process(self, todo: list[int]) -> bool:
        return self.workers <= 1 or len(todo) <= 1

    def _run(self, run: _Run) -> None:
        queue = collections.deque(run.job.todo(run.finished))
        retries: collections.Counter[int] = collections.Counter()
        workers: list[_Worker] = []
        stopping, deaths = False, 0
        try:
            warm_kernels(run.job.params)  # once here, not in every worker
            workers = [_Worker.start(run.job) for _ in range(min(self.workers, len(queue)))]
            while workers:
                if run.flag.signum is not None and not stopping:
                    stopping = True
                    queue.clear()
                    for w in workers:
                        w.stop()
                if not stopping:
                    for w in workers:  # every idle worker gets a shard, or is told to end
                        if w.shard is None and not w.stopped:
                            if queue:
                                w.shard = queue.popleft()
                                w.send(("run", w.shard))
                            else:
                                w.stop()
                ready = multiprocessing.connection.wait([w.conn for w in workers], timeout=0.2)
                error = None
                for w in [w for w in workers if w.conn in ready]:
                    dead = False
                    try:
                        while w.conn.poll():
                            msg = _recv(w.conn)
                            kind, k = msg[0], msg[1]
                            if kind == "start":
                                run.starts[k].append(msg[2])
                            elif kind == "progress":
                                run.report(k, msg[2])
                            elif kind == "done":
                                run.done(k, msg[2])
                                run.busy.append(msg[3])
                                w.shard = None
                            elif kind == "stopped":
                                run.busy.append(msg[2])
                                w.shard = None
                            elif kind == "error":
                                error, w.shard = msg[2], None
                    except (EOFError, OSError):
                        dead = True  # it exited, or died
                    if not dead:
                        continue
                    w.close()
                    workers.remove(w)
                    if w.shard is not None and not stopping:  # died under a shard: run it again
                        retries[w.shard] += 1
                        if retries[w.shard] > RETRIES:
                            raise RuntimeError(f"the worker training shard {w.shard} died {retries[w.shard]} times "
                                               f"(exit code {w.proc.exitcode}); see its messages above")
                        queue.appendleft(w.shard)
                    busy = sum(v.shard is not None for v in workers)
                    if not stopping and error is None and len(workers) < min(self.workers, busy + len(queue)):
                        deaths += 1
                        if deaths > RETRIES * (len(run.job.plan) + self.workers):  # pragma: no cover
                            raise RuntimeError("worker processes keep dying; see their messages above")
                        workers.append(_Worker.start(run.job))
                if error is not None:
                    raise error
            if stopping:
                raise run.interrupted()
        finally:
            for w in workers:  # an error or an exception here: no worker outlives the run
                w.proc.kill()
                w.close()


class _Worker:
    """One worker process and the driver's end of its socket."""

    open_fds: set[int] = set()  # the driver's ends of every live worker's socket

    def __init__(self, proc, conn):
        self.proc, self.conn, self.shard, self.stopped = proc, conn, None, False

    @classmethod
    def start(cls, job: RunJob) -> "_Worker":
        ours, theirs = socket.socketpair()
        # the child closes the driver's ends (its own and its siblings'), so a worker sees
        # EOF when the driver closes its socket
        inherited = sorted(cls.open_fds | {ours.fileno()})
        proc = multiprocessing.get_context("fork").Process(
            target=_forked_worker, args=(theirs.fileno(), os.getpid(), inherited), name="cpreplicate-worker")
        proc.start()
        theirs.close()
        conn = multiprocessing.connection.Connection(ours.detach())
        cls.open_fds.add(conn.fileno())
        w = cls(proc, conn)
        w.send(("job", job))
        return w

    def send(self, msg) -> None:
        with contextlib.suppress(OSError):  # it died: the loop sees it
            _send(self.conn, msg)

    def stop(self) -> None:
        """Tell it to end (it stops its shard, if any, and exits)."""
        self.send(("stop",))
        self.stopped = True

    def close(self) -> None:
        self.open_fds.discard(self.conn.fileno())
        self.conn.close()
        self.proc.join(timeout=30)


def _send(conn, msg) -> None:
    """Plain pickle of plain data and numpy arrays (no tensors: training holds none), never
    multiprocessing's pickler, which hands torch tensors over as shared-memory file
    descriptors that need a process tree multiprocessing made."""
    conn.send_bytes(pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL))


def _recv(conn):
    return pickle.loads(conn.recv_bytes())


WORKER_NAME = b"cpreplicate-wkr"  # a worker's /proc/PID/comm (at most 15 bytes)


def _forked_worker(fd: int, driver: int, inherited: list[int]) -> None:  # pragma: no cover - runs in a worker
    """A forked worker's start: a session of its own (a terminal's Ctrl-C is the driver's),
    the default signal dispositions of a fresh interpreter instead of the driver's
    handlers, none of the driver's sockets, then `_worker_main`."""
    os.setsid()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.default_int_handler if sig == signal.SIGINT else signal.SIG_DFL)
    for other in inherited:
        with contextlib.suppress(OSError):
            os.close(other)
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").prctl(15, ctypes.c_char_p(WORKER_NAME))  # PR_SET_NAME
    _worker_main(fd, driver)


def _worker_main(fd: int, driver: int) -> None:  # pragma: no cover - runs in a worker process
    die_with_parent(driver)
    conn = multiprocessing.connection.Connection(fd)
    _, job = _recv(conn)
    set_threads(job.params)
    keep_freed_memory()
    while True:
        try:
            msg = _recv(conn)
        except EOFError:
            return
        if msg[0] == "stop":
            return
        k = msg[1]
        started = time.perf_counter()
        path = shard_path(job.sdir, k)
        try:
            state = _shard_state(job, k, read_shard_bytes(path))
            _send(conn, ("start", k, 0 if state is None else state["episode"]))
            last = [0.0]
            stop = [False]

            def save(st: dict) -> None:
                checkpoints.write_checkpoint(path, job.shard_blob(k, st))

            def report(batch: Batch) -> None:
                now = time.perf_counter()
                if now - last[0] >= REPORT_SECONDS or not batch.learning(job.params):
                    last[0] = now
                    _send(conn, ("progress", k, _progress_of(k, batch)))

            def should_stop() -> bool:
                while not stop[0] and conn.poll():
                    stop[0] = _recv(conn)[0] == "stop"
                return stop[0]

            result = run_shard(job.shard_specs(k), job.params, state, save, report, should_stop, job.bounds()[k])
        except BaseException as exc:  # noqa: BLE001 - the driver re-raises it
            _send(conn, ("error", k, exc if _picklable(exc) else RuntimeError(f"{type(exc).__name__}: {exc}")))
            return
        if result is None:
            _send(conn, ("stopped", k, time.perf_counter() - started))
            return
        _send(conn, ("done", k, result, time.perf_counter() - started))


def _picklable(exc: BaseException) -> bool:
    try:
        pickle.loads(pickle.dumps(exc))
        return True
    except Exception:  # noqa: BLE001 - any failure to round-trip means: send it as text
        return False


# --------------------------------------------------------------------------------------
# ray: one task per shard
# --------------------------------------------------------------------------------------
class ShardStore:
    """A Ray actor on the driver's node: the shards' checkpoints (files beside the run's),
    their progress, and the driver's request to stop."""

    def __init__(self, sdir: str):
        self.sdir, self.stop = Path(sdir), False
        self.progress: dict[int, tuple] = {}
        self.starts: list[tuple[int, int]] = []

    def load(self, k: int) -> bytes | None:
        return read_shard_bytes(shard_path(self.sdir, k))

    def save(self, k: int, data: bytes) -> bool:
        write_bytes_atomic(shard_path(self.sdir, k), data)
        return self.stop

    def started(self, k: int, episode: int) -> None:
        self.starts.append((k, episode))

    def report(self, k: int, prog: tuple) -> bool:
        self.progress[k] = prog
        return self.stop

    def poll(self) -> tuple[dict, list]:
        return dict(self.progress), list(self.starts)

    def request_stop(self) -> None:
        self.stop = True


def _ray_shard(job: RunJob, k: int, store, fingerprint: str):  # pragma: no cover - runs in a Ray worker
    """One shard as a Ray task: resumes from the shard's latest checkpoint (so a retry after
    its worker or node died loses only the episodes since), saves through `store`."""
    import ray

    if code_fingerprint() != fingerprint:
        raise BadInput(f"the Ray worker on {socket.gethostname()} runs other cpreplicate code or package versions "
                       "than the driver; install the same cpreplicate (and torch, numpy, numba) on every node")
    set_threads(job.params)
    keep_freed_memory()
    started = time.perf_counter()
    state = _shard_state(job, k, ray.get(store.load.remote(k)))
    ray.get(store.started.remote(k, 0 if state is None else state["episode"]))
    flags = {"stop": False, "last": 0.0}

    def save(st: dict) -> None:
        flags["stop"] |= ray.get(store.save.remote(k, checkpoint_bytes(job.shard_blob(k, st))))

    def report(batch: Batch) -> None:
        now = time.perf_counter()
        if now - flags["last"] >= REPORT_SECONDS:
            flags["last"] = now
            flags["stop"] |= ray.get(store.report.remote(k, _progress_of(k, batch)))

    result = run_shard(job.shard_specs(k), job.params, state, save, report, lambda: flags["stop"], job.bounds()[k])
    return k, result, time.perf_counter() - started


class RayExecutor(_Sharded):
    name = "ray"

    def __init__(self, ray, workers: int):
        super().__init__(workers)
        self.ray = ray

    def _run(self, run: _Run) -> None:
        ray = self.ray
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
        store = ray.remote(num_cpus=0)(ShardStore).options(scheduling_strategy=here).remote(str(run.job.sdir))
        task = ray.remote(_ray_shard).options(num_cpus=run.job.params.threads, max_retries=RETRIES, retry_exceptions=False)
        queue = collections.deque(run.job.todo(run.finished))
        inflight: dict = {}
        fingerprint, stopping, polled = code_fingerprint(), False, 0.0
        try:
            while queue or inflight:
                if run.flag.signum is not None and not stopping:
                    stopping = True
                    queue.clear()
                    ray.get(store.request_stop.remote())
                while queue and len(inflight) < self.workers:
                    k = queue.popleft()
                    inflight[task.remote(run.job, k, store, fingerprint)] = k
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=0.2)
                for ref in ready:
                    k = inflight.pop(ref)
                    _, result, busy = ray_result(ray, ref, f"shard {k}")
                    run.busy.append(busy)
                    if result is not None:
                        run.done(k, result)
                if time.perf_counter() - polled >= REPORT_SECONDS:
                    polled = time.perf_counter()
                    progress, starts = ray.get(store.poll.remote())
                    run.starts.clear()
                    for k, episode in starts:
                        run.starts[k].append(episode)
                    for k, prog in progress.items():
                        if any(v == k for v in inflight.values()):
                            run.report(k, prog)
            if stopping:
                raise run.interrupted()
        finally:
            with contextlib.suppress(Exception):
                _, starts = ray.get(store.poll.remote(), timeout=10)
                run.starts.clear()
                for k, episode in starts:
                    run.starts[k].append(episode)
            for ref in inflight:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            with contextlib.suppress(Exception):
                ray.kill(store)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("cpreplicate.engine.executors is a library; run `cpreplicate train`")
