"""The sensitivity study: why the paper differs, cell by cell (issue 11).

Reads top to bottom:
  1. the pilot: plain gradient ascent on raw returns at gamma = 1 with every candidate step
     at once; the largest step at which no pilot seed diverges is the step of `lr: pilot` cells
  2. the cells (params.yaml `sensitivity.cells`) as train params at each gamma
  3. training, in two rounds of `reinforce.train_many` (every learner of a round in one job,
     whatever its cell and gamma, on the engine's executor: `sensitivity.executor` local
     worker processes or Ray tasks, the same files either way): round 1 is every cell at gamma = 1 and the swept cells at
     every gamma; round 2 sweeps the best cell at gamma = 1 (`analysis.study.best_cell`), if it is
     not swept already. Every learner runs with `stop: all`: it records each stop rule's
     first firing and a policy snapshot then, and stops once every rule has fired.
  4. the 100-trial evaluation (sample mode, the paper's reading) of every snapshot
  5. `analysis.study.score_study` against the published claims (params report.published),
     which names the winning (cell, rule) on seeds 0..seeds-1
  6. round 3, the fresh seeds: the winner's cell and the default cell train seeds
     seeds..seeds+fresh_seeds-1 at gamma = 1 (runs/<cell>/fresh-gamma-1.0/), are evaluated,
     and the study is scored again with them: scores.json's `fresh` says whether they confirm
     the winner. The winner is fixed before these seeds are trained.

Outputs (`out`, default data/sensitivity/): pilot.json, runs/<cell>/gamma-<G>/ (train's
files), evals.json and scores.json. Work in progress lives in `work_dir(out)`, beside it:
a finished round's run directories and an unfinished round's checkpoint, so an interrupted
study resumes where it stopped (a run directory counts as done only if its summary.json is
of exactly the configuration asked for).
"""

from __future__ import annotations

import contextlib
import re
import shutil
from pathlib import Path
from typing import Callable

import numpy as np

from cpreplicate.dataio import formats
from cpreplicate.engine import reinforce
from cpreplicate.engine.raysession import ray_session
from cpreplicate.analysis.claims import Published
from cpreplicate.analysis.study import Cell, CellRun, Study, best_cell, score_study, write_scores
from cpreplicate.analysis.verdict import COLLAPSE_STEPS
from cpreplicate.task.cartpole import MAX_STEPS
from cpreplicate.dataio.config import STOP_RULES, CellParams, Params, TrainParams, gamma_dirname
from cpreplicate.errors import BadInput
from cpreplicate.dataio.files import (SENSITIVITY_RUN, STUDY_RUNS, check_own_dir, check_replaceable_dir, claim_output_dir,
                               remove_leftovers, staged_dir, work_dir)
from cpreplicate.dataio.rundirs import check_seed_dirs, read_summary
from cpreplicate.signals import InterruptFlag

EVAL_MODE = "sample"  # the paper's policy acts stochastically; published.yaml judges sample mode
PILOT_NAME, EVALS_NAME, SCORES_NAME, RUNS_NAME = "pilot.json", "evals.json", "scores.json", "runs"
FRESH_DIR = "fresh-" + gamma_dirname(1.0)  # runs/<cell>/FRESH_DIR: the fresh seeds at gamma = 1
PILOT_TAIL = 50  # a pilot seed has collapsed if its last PILOT_TAIL episodes average < COLLAPSE_STEPS


# --------------------------------------------------------------------------------------
# 1. The pilot
# --------------------------------------------------------------------------------------
def pilot_params(p: Params, lr: float) -> TrainParams:
    return _study_train(p).model_copy(update={"optimizer": "sgd", "normalize_returns": False, "discount_weights": False,
                                              "lr": lr, "max_episodes": p.sensitivity.pilot.episodes, "stop": "none"})


def collapsed(steps: np.ndarray) -> bool:
    return float(np.mean(steps[-PILOT_TAIL:])) < COLLAPSE_STEPS


def run_pilot(p: Params, work: Path, interrupt: InterruptFlag) -> dict:
    """Every candidate step of the pilot in one job; pilot.json's content."""
    pilot = p.sensitivity.pilot
    runs = [reinforce.Run(1.0, pilot.seeds, pilot_params(p, lr), work / "pilot" / f"lr-{lr!r}") for lr in pilot.lrs]
    done = _train_round(runs, work / "pilot.ckpt", interrupt, None)
    rows: list[dict] = []
    ok: list[float] = []
    for lr, run in zip(pilot.lrs, done):
        summary, curves = read_run(run.out)
        diverged = sorted(int(k) for k, v in summary.seeds.items() if v.stopped == formats.DIVERGED)
        fell = sorted(s for s, steps in curves.items() if s not in diverged and collapsed(np.asarray(steps)))
        rows.append({"lr": lr, "diverged": diverged, "collapsed": fell,
                     "last_mean": {str(s): float(np.mean(steps[-PILOT_TAIL:])) for s, steps in sorted(curves.items())}})
        if not diverged and not fell:
            ok.append(lr)
    if not ok:
        raise BadInput(f"sensitivity.pilot: every step of {pilot.lrs} diverged or collapsed; add smaller steps")
    return formats.validate(formats.Pilot, {
        "gamma": 1.0, "optimizer": "sgd", "normalize_returns": False, "seeds": pilot.seeds, "episodes": pilot.episodes,
        "rule": (f"the largest step at which no seed's parameters become non-finite and none's last {PILOT_TAIL} "
                 "episodes average fewer than the collapse level"),
        "candidates": rows, "chosen": max(ok)}, work / "pilot.json").model_dump(mode="json")


# --------------------------------------------------------------------------------------
# 2. Cells as train params
# --------------------------------------------------------------------------------------
def read_run(run_dir: Path) -> tuple[formats.TrainSummary, dict[int, np.ndarray]]:
    summary = read_summary(run_dir)
    episodes = {int(k): v.episodes for k, v in summary.seeds.items()}
    return summary, formats.read_curves(run_dir / formats.CURVES_NAME, episodes)


def _study_train(p: Params) -> TrainParams:
    """The train block as the study runs it: its budget, stop all (every rule recorded), on
    the study's executor."""
    s = p.sensitivity
    return p.train.model_copy(update={"max_episodes": s.max_episodes, "stop": "all", "executor": s.executor,
                                      "workers": s.workers})


def g_max(gamma: float) -> float:
    """The largest return, of a 200-step episode: (1 - gamma^200) / (1 - gamma)."""
    return float(MAX_STEPS) if gamma == 1.0 else (1.0 - gamma**MAX_STEPS) / (1.0 - gamma)


def cell_params(p: Params, cell: CellParams, gamma: float, pilot_lr: float | None) -> TrainParams:
    lr = p.train.lr if cell.lr is None else pilot_lr if cell.lr == "pilot" else cell.lr
    if lr is None:
        raise ValueError("a pilot cell needs the pilot's step")
    if cell.scale_lr:
        lr = lr * MAX_STEPS / g_max(gamma)
    update = {k: v for k, v in cell.model_dump(include={"optimizer", "normalize_returns", "discount_weights", "dtype"}).items()
              if v is not None}
    return _study_train(p).model_copy(update={**update, "lr": lr})


def cell_choices(p: Params, cell: CellParams, pilot_lr: float | None) -> dict:
    """What the cell trains with at gamma = 1, as the report's tables name it."""
    t = cell_params(p, cell, 1.0, pilot_lr)
    return {"optimizer": t.optimizer, "lr": t.lr, "normalize_returns": t.normalize_returns,
            "discount_weights": t.discount_weights, "dtype": t.dtype, "scale_lr": cell.scale_lr}


def cell_runs(p: Params, name: str, gammas: list[float], pilot_lr: float | None, root: Path) -> list[reinforce.Run]:
    s = p.sensitivity
    out = []
    for g in gammas:
        n = s.seeds if g == 1.0 else s.sweep_seeds
        out.append(reinforce.Run(g, list(range(n)), cell_params(p, s.cells[name], g, pilot_lr),
                                 root / name / gamma_dirname(g)))
    return out


# --------------------------------------------------------------------------------------
# 3. Training rounds
# --------------------------------------------------------------------------------------
def _is_done(run: reinforce.Run) -> bool:
    """A run directory of a previous attempt holds exactly this run."""
    try:
        summary = read_summary(run.out)
    except BadInput:
        return False
    want = run.params.model_dump(exclude={"gammas", "seeds", *formats.EXECUTION_KEYS})
    return summary.gamma == run.gamma and summary.params == want and summary.seed_ids() == sorted(run.seeds)


def _run_key(run: reinforce.Run) -> str:
    return reinforce.json_key([run.gamma, sorted(run.seeds), run.params.model_dump()])


def _train_round(runs: list[reinforce.Run], ckpt: Path, interrupt: InterruptFlag, progress) -> list[reinforce.Run]:
    """Train the runs not done yet: one train_many job per dtype (learners of one batch
    share it). A run identical to another (at gamma = 1, sgd-scaled is sgd and
    discount-weights is default) trains once and is copied. Returns `runs`."""
    todo = [r for r in runs if not _is_done(r)]
    first: dict[str, reinforce.Run] = {}
    for r in todo:
        first.setdefault(_run_key(r), r)
    unique = list(first.values())
    for dtype in sorted({r.params.dtype for r in unique}):
        reinforce.train_many([r for r in unique if r.params.dtype == dtype], ckpt.with_name(f"{ckpt.stem}-{dtype}.ckpt"),
                     progress=progress, interrupt=interrupt)
    for r in todo:
        source = first[_run_key(r)]
        if source is not r:
            with staged_dir(r.out) as staging:  # whole or not at all, as a trained run
                shutil.copytree(source.out, staging, dirs_exist_ok=True)
    return runs


# --------------------------------------------------------------------------------------
# 4. Evaluating every snapshot
# --------------------------------------------------------------------------------------
def evaluate_snapshots(run_dir: Path, trials: int, eval_seed: int) -> dict[str, dict[str, list[int]]]:
    """rule -> seed -> the 100-trial returns (sample mode) of that rule's snapshot, for
    every seed whose summary.json entry says the rule fired (its seed-N/ directories checked
    as `cpreplicate evaluate` checks them)."""
    from cpreplicate.engine.policy import load_policies
    from cpreplicate.engine.trials import evaluate_batch

    summary = read_summary(run_dir)
    policies_of = check_seed_dirs(run_dir, summary, require_policies=True)
    out: dict[str, dict[str, list[int]]] = {}
    for rule in STOP_RULES:
        paths = [(s, p.parent / formats.snapshot_name(rule)) for s, p in sorted(policies_of.items())
                 if summary.seeds[str(s)].stops[rule] is not None]
        if not paths:
            out[rule] = {}
            continue
        returns = evaluate_batch(load_policies([path for _, path in paths]), [s for s, _ in paths], trials, EVAL_MODE,
                                 eval_seed)
        out[rule] = {str(s): [int(x) for x in row] for (s, _), row in zip(paths, returns)}
    return out


# --------------------------------------------------------------------------------------
# 5. The study as analysis.study.Study, and the whole command
# --------------------------------------------------------------------------------------
def _cell_run(d: Path, evals: dict) -> CellRun:
    """One run directory and its snapshots' evaluations (evals.json's entry for it)."""
    summary, curves = read_run(d)
    return CellRun(
        gamma=summary.gamma, budget=summary.params["max_episodes"],
        stops={r: {int(k): v.stops[r] for k, v in summary.seeds.items()} for r in STOP_RULES},
        curves={s: np.asarray(v) for s, v in curves.items()},
        diverged=tuple(sorted(int(k) for k, v in summary.seeds.items() if v.stopped == formats.DIVERGED)),
        evals={r: {int(s): v for s, v in evals[r].items()} for r in STOP_RULES},
    )


def load_study(root: Path, evals: dict, described: dict[str, dict], default: str, best: str | None,
               control: str | None = None) -> Study:
    """runs/<cell>/gamma-<G>/ (and runs/<cell>/FRESH_DIR/, the fresh seeds) and evals.json's
    content as an analysis.study.Study."""
    cells, fresh = {}, {}
    for name, info in described.items():
        runs = {}
        for d in sorted((root / name).glob("gamma-*")):
            run = _cell_run(d, evals[name][d.name])
            runs[run.gamma] = run
        if (root / name / FRESH_DIR).is_dir():
            fresh[name] = _cell_run(root / name / FRESH_DIR, evals[name][FRESH_DIR])
        cells[name] = Cell(name=name, describe=info["describe"], choices=info["choices"], runs=runs)
    return Study(cells=cells, default=default, best=best, control=control, fresh=fresh)


def fresh_runs(p: Params, names: list[str], pilot_lr: float | None, root: Path) -> list[reinforce.Run]:
    """The fresh seeds (after the study's) at gamma = 1 for each cell of `names`."""
    s = p.sensitivity
    seeds = list(range(s.seeds, s.seeds + s.fresh_seeds))
    return [reinforce.Run(1.0, seeds, cell_params(p, s.cells[n], 1.0, pilot_lr), root / n / FRESH_DIR) for n in names]


def run_study(p: Params, out: Path, published: Published, reference_timing: dict | None, confidence: float,
              progress: Callable[[str], None] = lambda msg: None, fresh: bool = False,
              interrupt: InterruptFlag | None = None) -> dict:
    """The whole study into `out`; returns scores.json's content."""
    with claim_output_dir(Path(out), SENSITIVITY_RUN) as out:  # replaces only a study's files; locked
        check_replaceable_dir(out / RUNS_NAME, STUDY_RUNS, "--out")
        work = work_dir(out)
        check_own_dir(work, "the sensitivity study's work directory")
        if fresh:
            shutil.rmtree(work, ignore_errors=True)
        remove_leftovers(out, re.escape(RUNS_NAME) + "|" + "|".join(map(re.escape, (PILOT_NAME, EVALS_NAME, SCORES_NAME))))
        return _study(p, out, work, published, reference_timing, confidence, progress, interrupt)


def _study(p: Params, out: Path, work: Path, published: Published, reference_timing: dict | None, confidence: float,
           progress: Callable[[str], None], interrupt: InterruptFlag | None) -> dict:
    """run_study's work, holding the output's lock."""
    s = p.sensitivity
    with contextlib.ExitStack() as stack:
        flag = interrupt if interrupt is not None else stack.enter_context(InterruptFlag())
        if s.executor == "ray":  # one connection for every round (each round's train_many uses it)
            stack.enter_context(ray_session(flag))
        progress("pilot")
        pilot = run_pilot(p, work, flag)
        lr = pilot["chosen"]
        described = {name: {"describe": c.describe, "choices": cell_choices(p, c, lr)} for name, c in s.cells.items()}
        gammas = [float(g) for g in p.train.gammas]
        others = [g for g in gammas if g != 1.0]
        runs_dir = work / "runs"
        round1 = [r for name in s.cells for r in cell_runs(p, name, [1.0], lr, runs_dir)]
        round1 += [r for name in s.sweep for r in cell_runs(p, name, others, lr, runs_dir)]
        progress(f"round 1: {sum(len(r.seeds) for r in round1)} learners, {len(round1)} runs")
        _train_round(round1, work / "round1.ckpt", flag, _echo(progress))
        with flag.immediate(_stopped("evaluating round 1", work)):
            evals = _evaluate_all(round1, p)
            best = best_cell(load_study(runs_dir, evals, described, s.default, None), published)
        if best not in s.sweep:
            round2 = cell_runs(p, best, others, lr, runs_dir)
            progress(f"round 2: sweeping the best cell at gamma = 1, {best}")
            _train_round(round2, work / "round2.ckpt", flag, _echo(progress))
            with flag.immediate(_stopped("evaluating round 2", work)):
                evals = _merge(evals, _evaluate_all(round2, p))
        def scored(study: Study) -> dict:
            return score_study(study, published, reference_timing, confidence, resamples=s.resamples,
                               seed=s.bootstrap_seed, min_effect=s.min_effect)

        with flag.immediate(_stopped("scoring", work)):
            winner = scored(load_study(runs_dir, evals, described, s.default, best, s.control))["winner"]
        # round 3: the winner, fixed above, and its baseline on seeds it was not chosen on
        names = list(dict.fromkeys([winner["cell"], winner["baseline"]["cell"] if winner["baseline"] else s.default]))
        round3 = fresh_runs(p, names, lr, runs_dir)
        progress(f"round 3: {winner['cell']} with {winner['rule']} and its baseline on fresh seeds "
                 f"{s.seeds}-{s.seeds + s.fresh_seeds - 1}")
        _train_round(round3, work / "round3.ckpt", flag, _echo(progress))
        with flag.immediate(_stopped("scoring", work)):
            evals = _merge(evals, _evaluate_all(round3, p))
            scores = scored(load_study(runs_dir, evals, described, s.default, best, s.control))
            if scores["winner"] != winner:
                raise AssertionError("the fresh seeds changed the study's winner")
    # the study's files, each whole: runs/ in one rename, then the JSON files
    with staged_dir(out / RUNS_NAME) as staging:
        for cell in sorted(runs_dir.iterdir()):
            shutil.copytree(cell, staging / cell.name)
    formats.write(out / PILOT_NAME, formats.validate(formats.Pilot, pilot, out / PILOT_NAME))
    evals_file = {"trials": p.evaluate.trials, "mode": EVAL_MODE, "seed": p.evaluate.seed, "cells": evals}
    formats.write(out / EVALS_NAME, formats.validate(formats.SnapshotEvals, evals_file, out / EVALS_NAME))
    write_scores(out / SCORES_NAME, scores)
    shutil.rmtree(work)
    return scores


def _stopped(phase: str, work: Path) -> str:
    """The message of a signal during `phase`, which has nothing of its own to save."""
    return f"interrupted while {phase}; the trained runs are kept in {work}"


def _evaluate_all(runs: list[reinforce.Run], p: Params) -> dict:
    evals: dict = {}
    for r in runs:
        cell, g = r.out.parent.name, r.out.name
        evals.setdefault(cell, {})[g] = evaluate_snapshots(r.out, p.evaluate.trials, p.evaluate.seed)
    return evals


def _merge(a: dict, b: dict) -> dict:
    out = {k: dict(v) for k, v in a.items()}
    for cell, per in b.items():
        out.setdefault(cell, {}).update(per)
    return out


def _echo(progress: Callable[[str], None]):
    last = [""]

    def report(prog: reinforce.Progress) -> None:
        # every 1000th episode and the end; a block of episodes (or a second group) can
        # report the same state again, which would print the same line twice
        if prog.episode % 1000 == 0 or prog.active == 0:
            line = f"episode {prog.episode}/{prog.max_episodes}, still learning {prog.active} of {prog.total}"
            if line != last[0]:
                last[0] = line
                progress(line)

    return report

