"""The leader stage: the Gym leaderboard's DQN (and zoo's DQN, and PPO) beside REINFORCE.

Section 4.2 of the paper compares REINFORCE with "the leading algorithm" of the old Gym
leaderboard (a DQN, 306 episodes, 12 minutes). This stage runs that comparison on this
machine with stable-baselines3 (SB3) on gymnasium's CartPole-v0, in the configurations of
`config.LEADER_CONFIGS` (params block `leader:`):

  leaderboard  DQN, 16-16 ReLU, Adam 1e-3, gamma 0.99, replay 1,000; unknowns documented
               in config.LeaderboardDQN;
  zoo          DQN with rl-baselines3-zoo's tuned CartPole hyperparameters (config.ZOO_SOURCE);
  ppo          PPO with SB3's defaults;

each on the first `n_seeds` of REINFORCE's seeds (train.seeds). Per run:

* training episodes are scored as REINFORCE's are: every finished episode's length is
  recorded (SB3's Monitor), and the run stops at the end of the episode at which the last
  100 episodes average >= 195 (Gym's rule, `stop: gym`), or when its step budget
  (`total_timesteps`) is used up (then it is censored, `stopped: max_steps`); the episode
  that the budget cuts short is not an episode of the curve. Gym's "episodes before solve"
  is `stops.gym_solved_at` of the curve, the function REINFORCE's summaries use;
* seeds: SB3's `seed=s` (python, numpy and torch generators, the action space), torch
  threads 1, and the training environment reset with `streams.train_env_seed(s)` (even,
  as REINFORCE's); a run is bit-reproducible (tests/stages/test_leader.py);
* the evaluation is REINFORCE's 100 trials (evaluate.trials, evaluate.seed), on the same
  environments: trial i of seed s resets with `trials.eval_env_seed(S, s, i)`. Mode
  greedy only, acting as SB3 does with deterministic=True (DQN: argmax of Q, ties to
  action 0; PPO: the likelier action);
* where: the engine's job executor (`engine.jobs`, `leader.executor`): `local` runs
  `workers` spawned processes side by side on this machine, `ray` one Ray task per run on
  a cluster; the files are the same either way, wall times aside;
* wall time: the run's own (each run alone in its process), and at the end of every
  episode (wall.csv), for a learning curve on a time axis;
* arithmetic (`leader.arithmetic`): `native` (the default) takes this CPU's kernels, so
  the curves, evaluations and summaries are reproducible on CPUs of the same vector
  instruction sets only; `pinned` loads every run's torch with `ARITHMETIC` in its
  environment (ATen's scalar `default` kernels instead of the CPU's AVX2/AVX-512 ones,
  MKL's conditional numerical reproducibility in COMPATIBLE mode), so they do not depend
  on the CPU (benchmarks/leader_dispatch.py measures it, tests/stages/test_leader_dispatch.py
  checks it), at about twice the stage's time. A pinned run needs a process whose torch
  is not loaded otherwise, so pinned runs go to spawned workers even with `workers` 1
  (`run_jobs`); summary.json records the setting (`arithmetic`).

For the time comparison on equal terms, the paper-style REINFORCE loop
(`reference.reference_until_solved`: per step a torch forward and a gymnasium step, as the
paper's code and SB3 both are) runs to the same Gym rule on the first `reference_seeds`
seeds; it writes data/leader/reference/ in the same formats (no evaluation).

Ctrl-C (SIGINT/SIGTERM) stops the stage at once: worker processes ignore the signals and
are killed by the driver, an in-process run stops at its next step, and every run that
had finished is kept in `files.work_dir(out)` (`data/.leader.ckpt/`, one JSON file per
run, with its job and package versions). The same command resumes from them; `--fresh`
discards them.

Outputs (docs/formats.md, `data/leader/`), written whole into a staging directory and
renamed into place: per configuration summary.json (formats.LeaderSummary), curves.csv,
wall.csv, timing.json (formats.LeaderTiming) and eval.json (formats.EvalRun).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import platform
import shutil
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np
from pydantic import TypeAdapter, ValidationError

from cpreplicate.dataio import formats
from cpreplicate.task.cartpole import ENV_ID, GYM_WINDOW, SOLVE_THRESHOLD
from cpreplicate.dataio.config import BASELINES_DQN_SOURCE, LEADER_CONFIGS, ZOO_PPO_SOURCE, ZOO_SOURCE, LeaderParams, Params, check_seeds
from cpreplicate.errors import BadInput
from cpreplicate.dataio.files import (LEADER_RUN, check_own_dir, claim_output_dir, dumps_json, read_regular, remove_leftovers,
                               staged_dir, work_dir, write_csv_atomic, write_json_atomic)
from cpreplicate.dataio.rundata import REFERENCE
from cpreplicate.engine.jobs import Abandoned
from cpreplicate.engine.jobs import run_jobs as run_on_executor
from cpreplicate.signals import InterruptFlag, StageInterrupted

ALGORITHM = {"leaderboard": "dqn", "zoo": "dqn", "ppo": "ppo", REFERENCE: "reinforce"}
SOURCE = {
    "leaderboard": ("Gym leaderboard's CartPole-v0 DQN entry (306 episodes; 16-16 ReLU, Adam 1e-3, gamma 0.99, "
                    "replay 1,000); the unknowns are cpreplicate.dataio.config.LeaderboardDQN's documented choices, the target "
                    "network's interval " + BASELINES_DQN_SOURCE),
    "zoo": ZOO_SOURCE + "; total_timesteps = its n_timesteps",
    "ppo": "stable-baselines3 PPO defaults; total_timesteps = " + ZOO_PPO_SOURCE,
    REFERENCE: ("the paper-style REINFORCE loop (cpreplicate.engine.reference: PyTorch example, Adam, standardised "
                "returns, gamma 1, lr = train.lr), run to Gym's rule"),
}
THREADS = 1
# Environment of every run's process, read when torch (ATen's kernel dispatch, MKL) loads:
# the same arithmetic whatever the CPU's vector units (issue 18, item 6).
ARITHMETIC = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE"}
STOP_SUM = GYM_WINDOW * SOLVE_THRESHOLD  # Gym's rule as REINFORCE's Learner.record applies it


# --------------------------------------------------------------------------------------
# The jobs: one run of one configuration on one seed, in a worker process
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    config: str
    seed: int
    hyper: dict  # the config block as a dict (SB3) or {"lr", "gamma", "max_episodes"} (reference)
    trials: int  # evaluation trials (0: none)
    eval_seed: int
    arithmetic: str = "native"  # leader.arithmetic: "pinned" runs with ARITHMETIC


@dataclass
class RunResult:
    config: str
    seed: int
    steps: list[int]
    elapsed: list[float]  # seconds since the run started, at the end of each episode
    stopped: str
    train_seconds: float
    eval_returns: list[int]
    eval_seconds: float


def arithmetic_pinned() -> bool:
    """Whether torch in this process runs (or, not loaded yet, will run) with ARITHMETIC:
    the variables are in the environment and a loaded torch took ATen's default kernels.
    (MKL reads MKL_CBWR at its first call; it is set before torch loads, so before that.)"""
    import sys

    if any(os.environ.get(k) != v for k, v in ARITHMETIC.items()):
        return False
    torch = sys.modules.get("torch")
    return torch is None or torch.backends.cpu.get_cpu_capability() == "DEFAULT"


def pin_arithmetic() -> None:
    """Put ARITHMETIC into this process's environment before torch loads (a worker's first
    step); BadInput when torch is already loaded with other kernels, which nothing can
    switch any more."""
    import sys

    if "torch" in sys.modules and not arithmetic_pinned():
        raise BadInput("torch is already loaded with this CPU's kernels; a leader run needs "
                       f"{' '.join(f'{k}={v}' for k, v in ARITHMETIC.items())} before torch loads")
    os.environ.update(ARITHMETIC)


def arithmetic_record() -> dict[str, str]:
    """summary.json's `arithmetic`: the variables every run's torch loaded with."""
    return dict(ARITHMETIC)


def _quiet() -> None:
    warnings.filterwarnings("ignore", message=".*CartPole-v0 is out of date.*")
    warnings.filterwarnings("ignore", category=UserWarning, module="stable_baselines3")


def make_model(config: str, hyper: dict, seed: int):
    """The SB3 model of `config` for `seed`, its training environment reset with the even
    `streams.train_env_seed(seed)` (SB3's `seed=` seeds its own generators)."""
    import gymnasium as gym
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.logger import Logger

    from cpreplicate.engine.streams import train_env_seed

    _quiet()
    h = {k: v for k, v in hyper.items() if k != "total_timesteps"}
    env = gym.make(ENV_ID)
    model: DQN | PPO
    if ALGORITHM[config] == "dqn":
        arch = h.pop("net_arch")
        model = DQN("MlpPolicy", env, policy_kwargs={"net_arch": list(arch)}, seed=seed, device="cpu", **h)
    else:
        model = PPO("MlpPolicy", env, seed=seed, device="cpu", **h)
    model.env.seed(train_env_seed(seed))  # type: ignore[union-attr]  # read at learn()'s first reset; set, as env was given
    # a logger of no outputs and no folder: learn() would otherwise configure its own, and
    # SB3's configure() makes a directory $TMPDIR/SB3-<timestamp> for every run, even with
    # no output formats (what it would log at verbose 0 is nothing either way)
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def _callback(budget: int, started: float, should_stop: Callable[[], bool] = lambda: False):
    from stable_baselines3.common.callbacks import BaseCallback

    class GymRule(BaseCallback):
        """Records every finished episode; stops at Gym's rule, at the step budget, or
        when `should_stop()` (an interrupt: the run is then discarded)."""

        def __init__(self) -> None:
            super().__init__()
            self.steps: list[int] = []
            self.elapsed: list[float] = []
            self.window = 0
            self.solved = False

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                ep = info.get("episode")
                if ep is None:
                    continue
                self.steps.append(int(ep["l"]))
                self.elapsed.append(time.perf_counter() - started)
                self.window += self.steps[-1] - (self.steps[-GYM_WINDOW - 1] if len(self.steps) > GYM_WINDOW else 0)
                if len(self.steps) >= GYM_WINDOW and self.window >= STOP_SUM:
                    self.solved = True
                    return False
            return self.num_timesteps < budget and not should_stop()

    return GymRule()


def greedy_actor(model):
    """obs -> action as SB3 acts with deterministic=True, without predict()'s per-call overhead."""
    import torch

    policy = model.policy
    policy.set_training_mode(False)

    def act(obs: np.ndarray) -> int:
        with torch.no_grad():
            return int(policy._predict(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1), deterministic=True)[0])

    return act


def evaluate_model(model, trials: int, eval_seed: int, seed: int) -> list[int]:
    """REINFORCE's evaluation environments for learner `seed` (trials.eval_env_seed)."""
    from cpreplicate.task.episodes import run_episodes
    from cpreplicate.engine.trials import eval_env_seed

    return run_episodes(greedy_actor(model), [eval_env_seed(eval_seed, seed, i) for i in range(trials)])


def run_job(job: Job, should_stop: Callable[[], bool] = lambda: False) -> RunResult:
    """One run (in a worker process, a Ray task, or this process). `should_stop` is polled
    every step of an SB3 run (in this process only: workers are killed instead). The
    stage's runs go through `run_jobs`, which runs a pinned one only where `arithmetic_pinned()`;
    here a pinned run refuses a torch loaded with other kernels (pin_arithmetic)."""
    if job.arithmetic == "pinned":
        pin_arithmetic()
    import torch

    torch.set_num_threads(THREADS)
    _quiet()
    if job.config == REFERENCE:
        from cpreplicate.engine.reference import reference_until_solved

        h = job.hyper
        steps, elapsed, seconds = reference_until_solved(h["max_episodes"], gamma=h["gamma"], seed=job.seed, lr=h["lr"])
        solved = len(steps) >= GYM_WINDOW and sum(steps[-GYM_WINDOW:]) >= STOP_SUM
        return RunResult(job.config, job.seed, steps, elapsed, "gym" if solved else "max_episodes", seconds, [], 0.0)
    # imported before the clock starts: a worker's first run must not pay for them
    for module in ("gymnasium", "stable_baselines3", "cpreplicate.engine.stops"):
        importlib.import_module(module)

    started = time.perf_counter()
    model = make_model(job.config, job.hyper, job.seed)
    cb = _callback(job.hyper["total_timesteps"], started, should_stop)
    model.learn(total_timesteps=job.hyper["total_timesteps"], callback=cb)
    if should_stop():
        raise Abandoned
    train_seconds = time.perf_counter() - started
    t = time.perf_counter()
    returns = evaluate_model(model, job.trials, job.eval_seed, job.seed) if job.trials else []
    return RunResult(job.config, job.seed, cb.steps, cb.elapsed, "gym" if cb.solved else "max_steps", train_seconds,
                     returns, time.perf_counter() - t)


# --------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------
def parse_configs(spec: str) -> list[str]:
    """'leaderboard,zoo' -> ['leaderboard', 'zoo']; BadInput naming an unknown one."""
    names = [p.strip() for p in spec.split(",")]
    for n in names:
        if n not in LEADER_CONFIGS:
            raise BadInput(f"--configs: unknown configuration {n!r}; allowed: {', '.join(LEADER_CONFIGS)}")
    if len(set(names)) != len(names):
        raise BadInput(f"--configs {spec!r}: a configuration is listed more than once")
    return names


def plan(params: Params, configs: list[str] | None = None, steps: int | None = None) -> tuple[list[Job], list[int]]:
    """The jobs of a stage run, every input checked (BadInput) before any work. `steps`
    overrides every configuration's total_timesteps (quick runs)."""
    lp: LeaderParams = params.leader
    configs = list(lp.configs) if configs is None else configs
    for c in configs:
        if c not in LEADER_CONFIGS:
            raise BadInput(f"unknown configuration {c!r}; allowed: {', '.join(LEADER_CONFIGS)}")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        raise BadInput(f"--steps {steps!r} is not allowed; a step budget is an integer >= 1")
    pool = list(params.train.seeds)
    if lp.n_seeds > len(pool) or lp.reference_seeds > len(pool):
        raise BadInput(f"leader.n_seeds {lp.n_seeds} / leader.reference_seeds {lp.reference_seeds}: "
                       f"train.seeds has only {len(pool)} seeds to take them from")
    seeds = check_seeds(pool[: lp.n_seeds], "leader seeds")
    jobs: list[Job] = []
    ref = {"lr": params.train.lr, "gamma": 1.0, "max_episodes": lp.reference_max_episodes}
    ref_seeds = check_seeds(pool[: lp.reference_seeds], "leader reference seeds") if lp.reference_seeds else []
    jobs += [Job(REFERENCE, s, ref, 0, params.evaluate.seed, lp.arithmetic) for s in ref_seeds]
    for c in configs:
        hyper = getattr(lp, c).model_dump()
        if steps is not None:
            hyper["total_timesteps"] = steps
        jobs += [Job(c, s, hyper, params.evaluate.trials, params.evaluate.seed, lp.arithmetic) for s in seeds]
    return jobs, seeds


# --------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------
def versions() -> dict[str, str]:
    from importlib.metadata import version

    out = {"python": platform.python_version()}
    for pkg in ("cpreplicate", "torch", "numpy", "gymnasium", "stable-baselines3"):
        try:
            out[pkg] = version(pkg)
        except Exception:  # pragma: no cover - a source tree without metadata
            out[pkg] = "unknown"
    return out


def _seed_summary(steps: list[int], stopped: str) -> dict:
    from cpreplicate.engine.stops import ema_solved_at, first_perfect, gym_solved_at, stop_episodes

    return {"episodes": len(steps), "solved_gym": gym_solved_at(steps), "solved_ema": ema_solved_at(steps),
            "first_perfect": first_perfect(steps), "env_steps": int(sum(steps)), "stopped": stopped,
            "stops": stop_episodes(steps)}


def build_outputs(config: str, jobs: list[Job], results: list[RunResult], workers: int, load: list[float],
                  out: Path) -> dict[str, Any]:
    """The validated models and rows of one configuration's directory (nothing written)."""
    from cpreplicate.engine.trials import ENV_SEED_DERIVATION
    from cpreplicate.analysis.stats import across_seeds, per_seed_stats

    hyper = jobs[0].hyper
    sb3 = config != REFERENCE
    empty = [r for r in results if not r.steps]
    if empty:
        raise BadInput(f"{config}: seed {empty[0].seed} finished no episode within its budget of "
                       f"{hyper['total_timesteps']} steps; give a larger budget")
    summary = {
        "config": config, "algorithm": ALGORITHM[config], "env_id": ENV_ID, "gamma": float(hyper["gamma"]),
        "hyperparameters": hyper, "source": SOURCE[config],
        "budget": hyper["total_timesteps"] if sb3 else hyper["max_episodes"], "budget_unit": "steps" if sb3 else "episodes",
        "versions": versions(), "threads": THREADS,
        "arithmetic": arithmetic_record() if jobs[0].arithmetic == "pinned" else None,
        "seeds": {str(r.seed): _seed_summary(r.steps, r.stopped) for r in results},
    }
    timing = {"per_seed": {str(r.seed): {"train_seconds": r.train_seconds, "eval_seconds": r.eval_seconds} for r in results},
              "threads": THREADS, "workers": workers, "load_average": load}
    d = out / config
    models: dict[str, Any] = {
        formats.SUMMARY_NAME: formats.validate(formats.LeaderSummary, summary, d / formats.SUMMARY_NAME),
        formats.TIMING_NAME: formats.validate(formats.LeaderTiming, timing, d / formats.TIMING_NAME),
    }
    if sb3 and jobs[0].trials:
        per = {str(r.seed): {**per_seed_stats(r.eval_returns), "stopped": r.stopped} for r in results}
        ev = {"gamma": float(hyper["gamma"]), "trials": jobs[0].trials, "seed": jobs[0].eval_seed,
              "env_seeds": ENV_SEED_DERIVATION,
              "modes": {"greedy": {"per_seed": per, "across_seeds": across_seeds([v["mean"] for v in per.values()])}}}
        models[formats.EVAL_NAME] = formats.validate(formats.EvalRun, ev, d / formats.EVAL_NAME)
    curves = [(r.seed, i, s) for r in results for i, s in enumerate(r.steps, start=1)]
    wall = [(r.seed, i, int(round(e * 1000))) for r in results for i, e in enumerate(r.elapsed, start=1)]
    return {"models": models, "curves": curves, "wall": wall}


class LeaderInterrupted(StageInterrupted):
    """SIGINT/SIGTERM stopped the stage; the runs that had finished are kept in `work`."""

    def __init__(self, signum: int, kept: int, total: int, work: Path):
        super().__init__(f"interrupted by signal {signum}; {kept} of {total} runs finished and are kept in {work}", signum)
        self.kept = kept


def run_jobs(jobs: list[Job], workers: int, progress: Callable[[RunResult, int, int], None] | None = None,
             interrupt: InterruptFlag | None = None, executor: Literal["local", "ray"] = "local") -> list[RunResult]:
    """Every job on the engine's job executor (`engine.jobs`: `workers` spawned processes,
    or Ray tasks), each process started with ARITHMETIC when the jobs are pinned. In this
    process instead when one local worker would do (workers 1, or one job) and the jobs are
    native or this process's torch runs with ARITHMETIC already (`arithmetic_pinned`), else
    in one spawned worker, so that a pinned run's arithmetic never depends on how this
    process loaded torch. Results in job order; `progress(result, done, total)` as each
    ends. When `interrupt` is raised the unfinished runs are abandoned (jobs.Abandoned)."""
    pinned = bool(jobs) and jobs[0].arithmetic == "pinned"
    count = [0]

    def done(i: int, r: RunResult) -> None:
        count[0] += 1
        if progress is not None:
            progress(r, count[0], len(jobs))

    return run_on_executor(run_job, jobs, executor, workers, env=ARITHMETIC if pinned else None,
                           here=not pinned or arithmetic_pinned(), done=done, interrupt=interrupt)


# --------------------------------------------------------------------------------------
# Resume: each finished run is kept in work_dir(out) as it ends, beside its job and the
# package versions; a rerun reuses a kept run only if both are the same (each run is
# bit-reproducible, so a resumed stage writes the files of an uninterrupted one, wall
# times aside). The directory goes once the stage's outputs are in place.
# --------------------------------------------------------------------------------------
def _kept_path(work: Path, job: Job) -> Path:
    return work / f"{job.config}-seed-{job.seed}.json"


def _kept_key(job: Job) -> dict:
    return json.loads(dumps_json({"job": asdict(job), "versions": versions()}))


KEPT_LIMIT = 256 << 20  # bytes of one kept run's file (a run's steps and returns: well under 1 MB)
KEPT_NAMES = r"[a-z]+-seed-[0-9]+\.json"  # _kept_path's names, for files.remove_leftovers


def _kept_sha(blob: dict) -> str:
    """The SHA-256 of a kept run's content (its canonical JSON without the checksum)."""
    return hashlib.sha256(dumps_json({k: v for k, v in blob.items() if k != "sha256"}).encode()).hexdigest()


def keep_result(work: Path, job: Job, result: RunResult) -> None:
    """Keep a finished run, with the SHA-256 of its content, as checkpoints carry one: an
    edited or damaged kept run is refused, never reused."""
    work.mkdir(parents=True, exist_ok=True)
    blob = json.loads(dumps_json({**_kept_key(job), "result": asdict(result)}))
    write_json_atomic(_kept_path(work, job), {**blob, "sha256": _kept_sha(blob)})


def kept_result(work: Path, job: Job) -> RunResult | None:
    """The kept run of `job`, or None (none kept, or one of other settings or versions).
    Read as checkpoints are (a regular file, no symlink, bounded: files.read_regular) and
    checked against its SHA-256: BadInput naming the file for an altered one."""
    path = _kept_path(work, job)
    if not os.path.lexists(path):
        return None
    try:
        blob = json.loads(read_regular(path, KEPT_LIMIT))
        if not isinstance(blob, dict) or blob.get("sha256") != _kept_sha(blob):
            raise BadInput(f"{path}: checksum mismatch, an altered or damaged kept run; "
                           f"run with --fresh to discard {work}")
        if {k: blob[k] for k in ("job", "versions")} != _kept_key(job):
            return None
        result = TypeAdapter(RunResult).validate_python(blob["result"], strict=False)
    except BadInput:
        raise
    except (OSError, ValueError, TypeError, KeyError, ValidationError, RecursionError) as exc:
        raise BadInput(f"{path}: not a finished leader run ({type(exc).__name__}); "
                       f"run with --fresh to discard {work}") from None
    if (result.config, result.seed) != (job.config, job.seed):
        raise BadInput(f"{path}: holds {result.config} seed {result.seed}; run with --fresh to discard {work}")
    return result


def _longest_first(jobs: list[Job]) -> list[int]:
    """Submission order: the reference loop, then DQN, then PPO (a rough longest-first
    schedule, so two workers finish close together); results are put back in plan order."""
    rank = {REFERENCE: 0, "zoo": 1, "leaderboard": 2, "ppo": 3}
    return sorted(range(len(jobs)), key=lambda i: (rank[jobs[i].config], i))


def run_leader(params: Params, out: Path = Path("data/leader"), configs: list[str] | None = None,
               steps: int | None = None, workers: int | None = None,
               progress: Callable[[RunResult, int, int], None] | None = None, fresh: bool = False,
               interrupt: InterruptFlag | None = None) -> dict[str, dict]:
    """Run the stage: train and evaluate every (configuration, seed), the reference loop
    on its seeds, and write `out` whole. Finished runs are kept in `work_dir(out)` as they
    end, so an interrupted stage (LeaderInterrupted) resumes where it stopped; `fresh`
    discards them first. Returns config -> summary dict."""
    jobs, _ = plan(params, configs, steps)
    workers = params.leader.workers if workers is None else workers
    if workers < 1:
        raise BadInput(f"--workers {workers} is not allowed; workers must be an integer >= 1")
    with claim_output_dir(Path(out), LEADER_RUN) as out:  # replaces only its own output; locked
        work = work_dir(out)
        check_own_dir(work, "the leader stage's kept runs")
        if fresh:
            shutil.rmtree(work, ignore_errors=True)
        remove_leftovers(work, KEPT_NAMES)
        return _run_jobs_and_write(params, jobs, out, work, workers, progress, interrupt)


def _run_jobs_and_write(params: Params, jobs: list[Job], out: Path, work: Path, workers: int, progress,
                        interrupt: InterruptFlag | None) -> dict[str, dict]:
    """run_leader's work, holding the output's lock: the jobs not kept yet, then `out` whole."""
    results: list[RunResult | None] = [kept_result(work, j) for j in jobs]
    load = [round(x, 2) for x in os.getloadavg()]
    todo = [i for i in _longest_first(jobs) if results[i] is None]
    kept = len(jobs) - len(todo)

    index = {(jobs[i].config, jobs[i].seed): i for i in todo}

    def finished(r: RunResult, done: int, total: int) -> None:
        i = index[r.config, r.seed]
        keep_result(work, jobs[i], r)
        results[i] = r
        if progress is not None:
            progress(r, kept + done, len(jobs))

    try:
        run_jobs([jobs[i] for i in todo], workers, finished, interrupt, params.leader.executor)
    except Abandoned:
        done = sum(r is not None for r in results)
        assert interrupt is not None and interrupt.signum is not None  # only a signal abandons the jobs
        raise LeaderInterrupted(interrupt.signum, done, len(jobs), work) from None
    by_config: dict[str, tuple[list[Job], list[RunResult]]] = {}
    for j, r in zip(jobs, results):
        js, rs = by_config.setdefault(j.config, ([], []))
        js.append(j)
        assert r is not None  # every job has run by now (kept or just finished)
        rs.append(r)
    built = {c: build_outputs(c, js, sorted(rs, key=lambda r: r.seed), workers, load, out) for c, (js, rs) in by_config.items()}
    with staged_dir(out) as staging:
        for c, b in built.items():
            d = staging / c
            for name, model in b["models"].items():
                formats.write(d / name, model)
            write_csv_atomic(d / formats.CURVES_NAME, formats.CURVES_HEADER, b["curves"])
            write_csv_atomic(d / formats.WALL_NAME, formats.WALL_HEADER, b["wall"])
    shutil.rmtree(work, ignore_errors=True)
    return {c: b["models"][formats.SUMMARY_NAME].model_dump(mode="json") for c, b in built.items()}
