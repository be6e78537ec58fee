"""REINFORCE (the paper's Algorithm 2) for many seeds at once: the run.

The learner is spread over the engine's modules, in the order a run uses them:
  1. streams: seeds -> each learner's own random streams (init, env resets, actions, dropout)
  2. rows: the batched policy: every learner's 4-128-2 network lives in one row of a flat
     parameter matrix, so one compiled call (or one numpy/torch call) serves all learners
  3. update: `rollout`, one CartPole-v0 episode for every active learner (compiled `_play`),
     then Eq. 3 returns, Eq. 23's gradient and one optimizer step per learner per episode
  4. stops: the stop rules; batch: one shard's learners trained episode by episode
  5. shards and checkpoints: memory-bounded chunks of seeds, shards for workers, their
     checkpoints; outputs: the output directory, written whole
  6. this module: `train` and `train_many`, the input checks and the run's execution
     (cpreplicate.engine.executors runs its shards here, in worker processes or on Ray)

Why it is fast: the per-step loop (policy forward, sampling, CartPole physics) is one
compiled function over all learners (numba), so a step costs well under a microsecond per
learner instead of a torch forward, a Categorical and a gymnasium step; the gradient and
the optimizer step are compiled loops over each learner's real steps and parameters
(backend `compiled`, cpreplicate.engine.compiled) or batched matmuls over the padded batch
(backends `torch` and `numpy`).

Why a learner does not depend on its batch-mates, or on the CPU: the compiled backend
reads only a learner's own row and real steps, every sum in an order its code fixes, with
no BLAS and no fused multiply-add (docs/arithmetic.md); each learner draws a fixed number
of random numbers per episode from its own generators. (The torch and numpy backends pad
each learner's episode to one of PAD_LENGTHS and its parameters to a multiple of 16
floats, so that their kernels compute each learner's slice alike whatever N is, on one
machine.) The tests pin solo == batch for every dtype and backend, and
tests/engine/test_dispatch.py pins the compiled backend's files under every CPU dispatch it can
force. That is also why a large seed set can be trained chunk after chunk with the same
results.

What it imports: parameters, gradients, checkpoints and policy.pt are numpy arrays and
files (cpreplicate.dataio.torchfile writes and reads torch.save's format without torch), so the
compiled backend trains, checkpoints and resumes without importing torch at all (about 2 s of start-up, which forked
workers would otherwise inherit and which decides how much a second worker gains). The
torch and numpy backends import it where they need it: autograd over a copy of the rows
in torch's memory, and torch.optim over the parameter matrix, which then lives in torch's
memory and is seen here as a numpy view (`TorchOptimizer`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from cpreplicate.dataio.config import check_gamma, check_seeds, TrainParams
from cpreplicate.dataio.files import claim_output_dir, TRAIN_RUN
from cpreplicate.engine import executors
from cpreplicate.engine.batch import Batch, CHOICE_KEYS, Finished, Spec, specs_of, unpack_finished
from cpreplicate.engine.checkpoints import (
    check_shard_dir,
    checkpoint_path,
    config_key,
    newest_state,
    remove_checkpoint_leftovers,
    remove_shards,
    resumable_checkpoint,
    shard_dir,
    shard_states,
)
from cpreplicate.engine.outputs import write_run
from cpreplicate.engine.shards import (
    Interrupted,
    keep_freed_memory,
    plan_shards,
    Progress,
    RunJob,
    set_threads,
    worth_splitting,
)
from cpreplicate.engine.stops import SOLVED_STOPS
from cpreplicate.engine.update import NUMPY_NO_DROPOUT
from cpreplicate.errors import BadInput
from cpreplicate.signals import InterruptFlag


def check_inputs(gamma: float, seeds, params: TrainParams) -> list[int]:
    """Everything `train` can refuse without touching a file; returns the sorted seeds."""
    check_gamma(gamma)
    # summary.json records lr, and strict JSON has no inf or nan. (A finite lr may still
    # take a learner to non-finite parameters: that learner stops as "diverged".)
    if not (math.isfinite(params.lr) and params.lr > 0):
        raise BadInput(f"lr {params.lr} is not allowed; the learning rate must be a finite number > 0")
    if params.backend == "numpy" and params.dropout > 0:
        raise BadInput(NUMPY_NO_DROPOUT)
    return check_seeds(seeds)


def train(
    gamma: float,
    seeds: list[int],
    params: TrainParams,
    out: Path,
    progress: Callable[[Progress], None] | None = None,
    resume: bool = True,
    fresh: bool = False,
    interrupt: InterruptFlag | None = None,
    stats: dict | None = None,
) -> dict:
    """Train one learner per seed for discount factor `gamma`; write policy.pt per seed
    (and policy-<rule>.pt per rule that fired, with stop none or all), curves.csv,
    summary.json and timing.json as the whole content of `out`. Returns the summary dict.

    A checkpoint (`checkpoint_path(out)`) of the same configuration is resumed; one that
    cannot be (another configuration, `resume=False`, corrupt) is a BadInput unless
    `fresh`, which discards it and starts over. SIGINT/SIGTERM (recorded by `interrupt`,
    or by a flag installed here) save a checkpoint and raise `Interrupted`.

    `params.executor` and `params.workers` say where the shards of seeds train (this
    process, worker processes, Ray tasks: cpreplicate.engine.executors); the files are the same
    whichever. `stats`, if given, receives how the run was executed (workers, shards, busy
    and wall seconds, shard restarts).
    """
    started = time.perf_counter()
    seeds = check_inputs(gamma, seeds, params)
    with claim_output_dir(Path(out), TRAIN_RUN) as out:  # replaceable, locked, leftovers gone
        specs = specs_of(gamma, seeds, params)
        finished = _execute(specs, params, config_key(gamma, seeds, params), checkpoint_path(out), shard_dir(out),
                            progress, resume, fresh, interrupt, stats)
        summary = write_run(gamma, finished, params, out, started)
        _discard_checkpoints(checkpoint_path(out), shard_dir(out))
    return summary


@dataclass(frozen=True)
class Run:
    """One `train` run's arguments, for `train_many`."""

    gamma: float
    seeds: list[int]
    params: TrainParams
    out: Path


def train_many(
    runs: list[Run],
    ckpt: Path,
    progress: Callable[[Progress], None] | None = None,
    resume: bool = True,
    fresh: bool = False,
    interrupt: InterruptFlag | None = None,
) -> list[dict]:
    """Train the learners of several runs as one: runs may differ in gamma and in the
    Choices fields of their params (optimizer, lr, normalize_returns, discount_weights),
    and must agree on the rest. Each run's output directory is byte for byte what
    `train(run.gamma, run.seeds, run.params, run.out)` writes (timing.json aside), because
    a learner does not depend on its batch-mates. One checkpoint, `ckpt`, holds them all
    (shard checkpoints beside it, `ckpt` with .shards); the rules are `train`'s."""
    started = time.perf_counter()
    if not runs:
        raise BadInput("train_many needs at least one run")
    shared = {json_key(r.params.model_dump(exclude={"gammas", "seeds", "gamma1_seeds", *CHOICE_KEYS})) for r in runs}
    if len(shared) > 1:
        raise BadInput("runs trained together must agree on every train setting but " + ", ".join(CHOICE_KEYS))
    params = runs[0].params
    specs, keys = [], []
    for r in runs:
        seeds = check_inputs(r.gamma, r.seeds, r.params)
        specs += specs_of(r.gamma, seeds, r.params)
        keys.append(config_key(r.gamma, seeds, r.params))
    if len({os.path.abspath(r.out) for r in runs}) < len(runs):
        raise BadInput("runs trained together need one output directory each")
    ckpt = Path(ckpt)
    sdir = ckpt.parent / f"{ckpt.name}.shards"
    with contextlib.ExitStack() as claims:
        outs = [claims.enter_context(claim_output_dir(Path(r.out), TRAIN_RUN)) for r in runs]
        finished = _execute(specs, params, {"runs": keys}, ckpt, sdir, progress, resume, fresh, interrupt, None)
        summaries, start = [], 0
        for r, out, key in zip(runs, outs, keys):
            n = len(key["seeds"])
            summaries.append(write_run(r.gamma, finished[start : start + n], r.params, out, started))
            start += n
        _discard_checkpoints(ckpt, sdir)
    return summaries


def json_key(obj) -> str:
    return json.dumps(obj, sort_keys=True)


def _execute(specs: list[Spec], params: TrainParams, key: dict, ckpt: Path, sdir: Path, progress, resume: bool,
             fresh: bool, interrupt: InterruptFlag | None, stats: dict | None) -> list[Finished]:
    """Train every learner of `specs` (resuming `ckpt` if it is this job's) to its end;
    returns them as Finished in `specs` order."""
    remove_checkpoint_leftovers(ckpt, sdir)
    saved = resumable_checkpoint(ckpt, key, resume, fresh, len(specs))
    check_shard_dir(sdir, ckpt, saved, fresh)
    plan = saved["plan"] if saved is not None else None
    plain = [[s, *c.plain()] for s, c in specs]
    states = shard_states(sdir, key, saved["plan"], plain) if saved is not None else {}

    with contextlib.ExitStack() as stack:
        flag = interrupt if interrupt is not None else stack.enter_context(InterruptFlag())
        if flag.signum is not None:  # a signal came before any work: nothing to save or discard
            raise Interrupted(ckpt if saved is not None else None, 0, flag.signum)
        # where the shards run (BadInput for an unusable executor: before anything is written)
        executor = stack.enter_context(executors.open_executor(params, flag))
        if fresh:
            ckpt.unlink(missing_ok=True)
            remove_shards(sdir)
        set_threads(params)
        keep_freed_memory()
        if plan is None:
            workers = executor.workers if params.workers is not None or worth_splitting(len(specs), params) else 1
            plan = plan_shards(len(specs), params, workers, executor.per_machine)
        finished = unpack_finished(saved["finished"]) if saved is not None else []
        job = RunJob(specs, plain, params, key, plan, ckpt, sdir)
        if executor.in_process(job.todo(finished)):
            t0 = time.perf_counter()
            finished = _train_here(job, saved, states, finished, flag, progress)
            if stats is not None:
                stats.update(executor="here", workers=1, shards=len(plan), wall=time.perf_counter() - t0,
                             busy=[time.perf_counter() - t0], starts={})
        else:
            finished = executor.run(job, saved, states, finished, flag, progress, stats)
    return sorted(finished, key=lambda f: f.index)


def _discard_checkpoints(ckpt: Path, sdir: Path) -> None:
    """The outputs are in place: only now are the checkpoints of no use (shards first: a
    run checkpoint without shards is still a whole run's state)."""
    remove_shards(sdir)
    ckpt.unlink(missing_ok=True)


def _train_here(job: RunJob, saved: dict | None, states: dict, finished: list[Finished], flag, progress) -> list[Finished]:
    """Every shard in this process, one after another (one worker, or one shard left)."""
    params, plan = job.params, job.plan
    batch: Batch | None = None
    chunk = 0
    unsaved = False  # episodes played since the checkpoint on disk

    def report() -> None:
        assert batch is not None  # reported while a chunk trains
        ours = batch.learners
        progress(
            Progress(
                episode=batch.episode,
                max_episodes=params.max_episodes,
                active=len(batch.active),
                solved=earlier_solved + sum(l.stopped in SOLVED_STOPS for l in ours),
                total=len(job.specs),
                recent_mean=(earlier_running + sum(l.running for l in ours)) / (len(finished) + len(ours)),
                chunk=chunk,
                chunks=len(plan),
                resumed=resumed,
            )
        )

    for chunk in job.todo(finished):
        # a chunk's learners exist only while it trains; it resumes from the furthest of
        # its saved states (this run checkpoint's, or a worker's shard checkpoint)
        ours = saved["batch"] if saved is not None and saved["chunk"] == chunk else None
        state = newest_state(ours, states.get(chunk))
        specs = job.shard_specs(chunk)
        batch = Batch.restore(state, specs, params) if state is not None else Batch.start(specs, params)
        resumed = batch.episode if state is not None else None  # for `report`
        unsaved = state is not None and state is not ours  # a shard checkpoint's state is not in the run's yet
        earlier_solved = sum(f.stopped in SOLVED_STOPS for f in finished)  # for `report`
        earlier_running = sum(f.running for f in finished)
        while batch.learning(params):
            if flag.signum is not None:
                if unsaved:
                    job.save(finished, chunk, batch)
                raise Interrupted(job.ckpt if job.ckpt.exists() else None, batch.episode, flag.signum, chunk, len(plan))
            batch.advance(params)
            unsaved = True
            if batch.episode % params.checkpoint_every == 0 and batch.active:
                job.save(finished, chunk, batch)
                unsaved = False
            if progress is not None:
                report()
        finished += batch.finished(job.bounds()[chunk])
        batch = None
        # A finished chunk is saved before the next starts, and the finished run before
        # its outputs are written: if writing them fails, a rerun only writes them.
        if unsaved:
            job.save(finished, chunk + 1)
            unsaved = False
    return finished
