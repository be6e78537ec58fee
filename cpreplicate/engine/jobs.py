"""Independent jobs (one call of a function each) on an executor: the leader stage's runs.

Training's learners go through `executors` (shards of one batch, checkpointed as they
train). A leader run is a whole stable-baselines3 or reference run that nothing checkpoints
inside, so it needs less: a process to run in, started with the environment its torch must
load with. The executor names are training's:

    local  up to `workers` spawned worker processes on this machine (fresh interpreters,
           each started with `env`, since ATen and MKL read their variables when torch
           loads); this process instead when one worker would do and `here` allows it
    ray    one Ray task per job (one CPU each, at most `workers` at once) on the cluster
           RAY_ADDRESS names, or on a local Ray instance when it is unset; `env` reaches
           every task's process through its runtime_env, set before it imports anything

`run_jobs` returns the results in job order, whatever order they finish in, and calls
`done(i, result)` in the driver as each job ends (the leader keeps each finished run then).
When the interrupt flag is raised the jobs under way are abandoned (`Abandoned`): local
workers ignore SIGINT/SIGTERM and are killed, Ray tasks are cancelled. A job's error is
raised in the driver. A local worker dies with a killed driver.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import signal
from typing import Any, Callable, Iterator, Literal, Sequence

from cpreplicate.engine.raysession import ray_result, ray_session
from cpreplicate.errors import BadInput
from cpreplicate.signals import SIGNALS, InterruptFlag, die_with_parent

RETRIES = 3  # Ray's retries of a job whose worker or node died
POLL_SECONDS = 0.25  # how often the driver looks at the interrupt flag while jobs run

Done = Callable[[int, Any], None]


class Abandoned(Exception):
    """An interrupt stopped the jobs under way before they finished (nothing to keep)."""


def run_jobs(fn: Callable[[Any, Callable[[], bool]], Any], jobs: Sequence[Any],
             executor: Literal["local", "ray"] = "local", workers: int = 1, env: dict[str, str] | None = None,
             here: bool = True, done: Done | None = None, interrupt: InterruptFlag | None = None) -> list[Any]:
    """`[fn(j, should_stop) for j in jobs]` on `executor` (see the module's docstring). `fn`
    must be a module-level function, importable where the jobs run. `should_stop()` says
    whether the interrupt flag is raised in this process; elsewhere it is always False,
    since workers are killed and tasks cancelled instead. In this process only with the
    local executor when one worker would do (`workers` 1, or one job) and `here`."""
    if workers < 1:
        raise BadInput(f"workers {workers} is not allowed; workers must be an integer >= 1")
    report = done or (lambda i, r: None)
    if not jobs:
        return []
    if executor == "ray":
        return _on_ray(fn, jobs, workers, env or {}, report, interrupt)
    if executor != "local":
        raise BadInput(f"executor {executor!r} is unknown; use local or ray")
    if (workers == 1 or len(jobs) == 1) and here:
        return _in_process(fn, jobs, report, interrupt)
    return _on_workers(fn, jobs, workers, env or {}, report, interrupt)


def _stopped(interrupt: InterruptFlag | None) -> bool:
    return interrupt is not None and interrupt.raised


def _never() -> bool:
    return False


def _call(fn, job):  # pragma: no cover - runs in a worker
    return fn(job, _never)


def _in_process(fn, jobs, report: Done, interrupt) -> list[Any]:
    out = []
    for i, j in enumerate(jobs):
        if _stopped(interrupt):
            raise Abandoned
        out.append(fn(j, lambda: _stopped(interrupt)))
        report(i, out[-1])
    return out


# --------------------------------------------------------------------------------------
# local: spawned worker processes
# --------------------------------------------------------------------------------------
def _init_worker(driver: int) -> None:
    """A worker's first step. Ctrl-C reaches the whole process group, but only the driver
    decides (it kills the workers), so no job dies inside a library on its own; and a
    worker dies with a killed driver instead of working on as an orphan."""
    die_with_parent(driver)
    for sig in SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


def _kill_workers(pool: cf.ProcessPoolExecutor) -> None:
    """Stop the workers now, their jobs unfinished (SIGKILL: they ignore SIGTERM). Python
    3.14 has `pool.kill_workers()`; before it the processes are only in `_processes`."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.kill()
    pool.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def _environment(env: dict[str, str]) -> Iterator[None]:
    """`env` in os.environ while the pool starts its workers (a spawned process gets the
    environment of the moment it starts, and reads it before any import), and the caller's
    environment back afterwards. ProcessPoolExecutor starts its spawned workers in
    submit(), so every submit happens inside."""
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _on_workers(fn, jobs, workers: int, env: dict[str, str], report: Done, interrupt) -> list[Any]:
    ctx = multiprocessing.get_context("spawn")
    pool = cf.ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx, initializer=_init_worker,
                                  initargs=(os.getpid(),))
    with _environment(env):
        futures = [pool.submit(_call, fn, j) for j in jobs]
    index = {f: i for i, f in enumerate(futures)}
    try:
        pending = set(futures)
        while pending:
            finished, pending = cf.wait(pending, timeout=POLL_SECONDS, return_when=cf.FIRST_COMPLETED)
            for f in sorted(finished, key=index.__getitem__):
                report(index[f], f.result())
            if pending and _stopped(interrupt):
                raise Abandoned
    except BaseException:
        _kill_workers(pool)
        raise
    pool.shutdown()
    return [f.result() for f in futures]


# --------------------------------------------------------------------------------------
# ray: one task per job
# --------------------------------------------------------------------------------------
def _on_ray(fn, jobs, workers: int, env: dict[str, str], report: Done, interrupt) -> list[Any]:
    with ray_session(interrupt) as ray:
        task = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)(_call)
        if env:
            task = task.options(runtime_env={"env_vars": dict(env)})
        results: list[Any] = [None] * len(jobs)
        todo = list(range(len(jobs)))
        inflight: dict = {}
        try:
            while todo or inflight:
                if _stopped(interrupt):
                    raise Abandoned
                while todo and len(inflight) < workers:
                    i = todo.pop(0)
                    inflight[task.remote(fn, jobs[i])] = i
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=POLL_SECONDS)
                for ref in ready:
                    i = inflight.pop(ref)
                    results[i] = ray_result(ray, ref, f"job {i}")
                    report(i, results[i])
        finally:
            for ref in inflight:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
        return results
