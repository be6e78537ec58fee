"""The job executor (cpreplicate.engine.jobs): results in job order, an environment that a
worker reads before any import, errors raised in the driver, an interrupt that abandons."""

from __future__ import annotations

import os
import sys
import time

import pytest

from cpreplicate.engine import jobs
from cpreplicate.errors import BadInput

VAR = "CPREPLICATE_TEST_JOB_VAR"


def where(job, should_stop):
    """A job's view of its process: its pid, VAR, and whether numpy was loaded before it ran."""
    time.sleep(job)
    return os.getpid(), os.environ.get(VAR), "numpy" in sys.modules


def fails(job, should_stop):
    if job == 1:
        raise BadInput("job 1 is bad")
    return job


def waits(job, should_stop):
    """Sleeps until told to stop (in this process) or for 30 s (in a worker)."""
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not should_stop():
        time.sleep(0.01)
    if should_stop():
        raise jobs.Abandoned
    return job


class _Flag:
    def __init__(self, after: float):
        self.at = time.monotonic() + after

    @property
    def raised(self) -> bool:
        return time.monotonic() >= self.at


def test_one_worker_runs_in_this_process_in_order():
    done = []
    out = jobs.run_jobs(where, [0.0, 0.0, 0.0], workers=1, done=lambda i, r: done.append(i))
    assert [r[0] for r in out] == [os.getpid()] * 3 and done == [0, 1, 2]


@pytest.mark.slow
def test_workers_are_fresh_processes_started_with_env_and_results_keep_job_order(monkeypatch):
    monkeypatch.delenv(VAR, raising=False)
    done = []
    # the first job sleeps longest: it finishes last, and still comes back first
    out = jobs.run_jobs(where, [1.0, 0.0, 0.0], workers=2, env={VAR: "set"}, done=lambda i, r: done.append(i))
    pids = {r[0] for r in out}
    assert os.getpid() not in pids and len(pids) == 2
    assert [r[1] for r in out] == ["set"] * 3  # in the worker's environment from its start
    assert VAR not in os.environ  # and not left in the driver's
    assert done[-1] == 0 and sorted(done) == [0, 1, 2]


@pytest.mark.slow
def test_a_job_that_may_not_run_here_goes_to_a_worker_even_alone():
    (pid, _, _), = jobs.run_jobs(where, [0.0], workers=1, here=False)
    assert pid != os.getpid()


@pytest.mark.slow
def test_a_jobs_error_is_raised_in_the_driver():
    with pytest.raises(BadInput, match="job 1 is bad"):
        jobs.run_jobs(fails, [0, 1, 2], workers=2)
    with pytest.raises(BadInput, match="job 1 is bad"):
        jobs.run_jobs(fails, [0, 1, 2], workers=1)


def test_an_interrupt_abandons_the_jobs_in_this_process():
    started = time.monotonic()
    with pytest.raises(jobs.Abandoned):
        jobs.run_jobs(waits, [0, 1], workers=1, interrupt=_Flag(0.2))  # type: ignore[arg-type]  # a stand-in with InterruptFlag.raised
    assert time.monotonic() - started < 10


@pytest.mark.slow
def test_an_interrupt_kills_the_workers_at_once():
    started = time.monotonic()
    with pytest.raises(jobs.Abandoned):
        jobs.run_jobs(waits, [0, 1], workers=2, interrupt=_Flag(1.0))  # type: ignore[arg-type]  # a stand-in with InterruptFlag.raised
    assert time.monotonic() - started < 20  # not the jobs' 30 s


@pytest.mark.parametrize("kwargs, needle", [
    ({"workers": 0}, "workers 0 is not allowed"),
    ({"executor": "slurm"}, "executor 'slurm' is unknown; use local or ray"),
])
def test_bad_settings_are_one_line(kwargs, needle):
    with pytest.raises(BadInput, match=needle):
        jobs.run_jobs(where, [0.0], **kwargs)


@pytest.mark.slow
def test_ray_tasks_are_started_with_env_and_keep_job_order(on_ray_cluster, monkeypatch):
    from ray import cloudpickle

    monkeypatch.delenv(VAR, raising=False)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers need not import this module
    try:
        done: list[int] = []
        out = jobs.run_jobs(where, [1.0, 0.0, 0.0], executor="ray", workers=2, env={VAR: "set"},
                            done=lambda i, r: done.append(i))
        with pytest.raises(BadInput, match="job 1 is bad"):  # a task's BadInput is one again
            jobs.run_jobs(fails, [0, 1], executor="ray", workers=2)
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert [r[1] for r in out] == ["set"] * 3 and os.getpid() not in {r[0] for r in out}
    assert sorted(done) == [0, 1, 2] and done[-1] == 0  # the slow first job ends last, and comes back first
    assert VAR not in os.environ
