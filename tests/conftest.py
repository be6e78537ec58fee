"""Shared fixtures: a small, deterministic fake data/ tree, built through the schema of
cpreplicate.dataio.formats (so it is in the formats docs/formats.md describes, and in nothing else)."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
import pytest

from cpreplicate.dataio import formats as F
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, SOLVE_THRESHOLD
from cpreplicate.dataio.config import TrainParams, gamma_dirname
from cpreplicate.dataio.files import write_csv_atomic
from cpreplicate.engine.stops import stop_episodes
from cpreplicate.analysis.stats import across_seeds, describe

REPO = Path(__file__).resolve().parents[1]
CAP = MAX_STEPS  # the fake curves are clipped to CartPole-v0's episode cap

# gamma -> (episode around which the fake learner reaches the cap, or None: never learns)
DEFAULT_LEARN_AT = {1.0: 40, 0.5: 90, 0.1: None}
DEFAULT_BASELINE = {"paper": 185.0, "pole-and-cart": 199.0, "lqr": float(MAX_STEPS)}


def _curve(rng: np.random.Generator, learn_at: int | None, episodes: int) -> np.ndarray:
    ep = np.arange(1, episodes + 1)
    if learn_at is None:
        return np.clip(rng.integers(8, 16, size=episodes), 1, CAP)
    level = 15 + (CAP - 15) / (1 + np.exp(-(ep - learn_at) / (learn_at / 8)))
    noise = rng.normal(0, 4, size=episodes)
    return np.clip(np.rint(level + noise), 1, CAP).astype(int)


def _summary_seed(steps: np.ndarray, stopped: str) -> F.TrainSeed:
    """The summary.json entry of one fake learner, computed from its steps as the engine does."""
    means = [steps[i : i + GYM_WINDOW].mean() for i in range(0, max(0, steps.size - GYM_WINDOW + 1))]
    solved_gym = next((i for i, m in enumerate(means) if m >= SOLVE_THRESHOLD), None)
    running, solved_ema = 10.0, None
    for i, r in enumerate(steps, start=1):
        running = 0.05 * r + 0.95 * running
        if solved_ema is None and running > SOLVE_THRESHOLD:
            solved_ema = i
    perfect = np.flatnonzero(steps >= CAP)
    return F.TrainSeed(
        episodes=int(steps.size),
        solved_gym=solved_gym,
        solved_ema=solved_ema,
        first_perfect=int(perfect[0]) + 1 if perfect.size else None,
        env_steps=int(steps.sum()),
        stopped=stopped,
        stops=stop_episodes(steps),
    )


def write_synthetic_data(
    root: Path,
    *,
    learn_at: Mapping[float, int | None] = DEFAULT_LEARN_AT,
    seeds: Sequence[int] = (0, 1, 2),
    episodes: int = 300,
    baseline_means: Mapping[str, float] = DEFAULT_BASELINE,
    eval_gammas: Sequence[float] | None = None,
    eval_means: Mapping[float, float] | None = None,
    diverged: Mapping[float, Sequence[int]] | None = None,
    seconds_per_episode: float = 0.05,
    trials: int = GYM_WINDOW,
) -> Path:
    """Write <root>/baseline, <root>/train, <root>/eval; return root.

    eval_gammas: gammas that get an eval file (default: all that learn); eval_means
    overrides the evaluation level per gamma (default: the cap for learners). diverged:
    gamma -> seeds whose parameters become non-finite halfway to learning (they stop with
    "diverged" and evaluate badly)."""
    rng = np.random.default_rng(12345)
    root = Path(root)
    diverged = {float(g): set(s) for g, s in (diverged or {}).items()}
    for ctrl, mean in baseline_means.items():
        ret = np.clip(np.rint(rng.normal(mean, 4.0, size=trials)), 1, CAP).astype(int)
        d = root / "baseline" / ctrl
        write_csv_atomic(d / F.RETURNS_NAME, F.RETURNS_HEADER, [[i, 1000 + i, int(r)] for i, r in enumerate(ret)])
        m = describe(ret)
        F.write(d / F.METRICS_NAME, F.BaselineMetrics(
            controller=ctrl, trials=trials, seed=0, **m, perfect_fraction=float(np.mean(ret >= CAP)),
            gym_error=m["std"] / 9, solved=bool(m["mean"] >= SOLVE_THRESHOLD)))
    if eval_gammas is None:
        eval_gammas = [g for g, a in learn_at.items() if a is not None]
    stopped_of: dict[float, dict[int, str]] = {}
    for g, at in learn_at.items():
        d = root / "train" / gamma_dirname(g)
        rows, seeds_info, longest = [], {}, 0
        for s in seeds:
            full = _curve(rng, None if at is None else at + 15 * s, episodes)
            info = _summary_seed(full, "max_episodes")
            if s in diverged.get(float(g), ()):  # stops, non-finite, before it learns
                full = full[: max(1, (at or episodes) // 2)]
                info = _summary_seed(full, "diverged")
            elif info.solved_gym is not None:  # the "gym" stopping rule
                full = full[: info.solved_gym + GYM_WINDOW]
                info = _summary_seed(full, "gym")
            seeds_info[str(s)] = info
            longest = max(longest, full.size)
            rows += [[s, i + 1, int(v)] for i, v in enumerate(full)]
        stopped_of[float(g)] = {int(k): v.stopped for k, v in seeds_info.items()}
        write_csv_atomic(d / F.CURVES_NAME, F.CURVES_HEADER, rows)
        F.write(d / F.SUMMARY_NAME, F.TrainSummary(
            gamma=float(g),
            params=TrainParams(max_episodes=episodes).model_dump(exclude={"gammas", "seeds", "executor", "workers"}),
            versions={"python": "3.12.0", "cpreplicate": "0.1.0", "torch": "2.13.0", "numpy": "2.4.6",
                      "gymnasium": "1.4.0"},
            threads=1,
            seeds=seeds_info,
        ))
        # the seeds of a gamma train together: the run lasts as long as its longest learner
        F.write(d / F.TIMING_NAME, F.Timing(wall_seconds=round(longest * seconds_per_episode, 3), threads=1))
    for g in eval_gammas:
        level = (eval_means or {}).get(g, float(CAP))
        modes = {}
        for mode in F.EVAL_MODES:
            per = {}
            for s in seeds:
                stopped = stopped_of.get(float(g), {}).get(s, "max_episodes")
                if stopped == "diverged":
                    ret = rng.integers(8, 16, size=trials)
                elif level >= CAP:
                    ret = np.full(trials, CAP)
                else:
                    ret = np.clip(np.rint(rng.normal(level, 5.0, size=trials)), 1, CAP).astype(int)
                per[str(s)] = F.SeedEval(**describe(ret), perfect_fraction=float(np.mean(ret >= CAP)),
                                         returns=[int(x) for x in ret], stopped=stopped)
            modes[mode] = F.ModeEval(per_seed=per, across_seeds=F.AcrossSeeds(**across_seeds([per[str(s)].mean for s in seeds])))
        F.write(root / "eval" / f"{gamma_dirname(g)}.json", F.EvalRun(
            gamma=float(g), trials=trials, seed=0, env_seeds="synthetic", modes=modes))
    return root


@pytest.fixture
def make_data(tmp_path: Path) -> Callable[..., Path]:
    """Factory: make_data(name="data", **kwargs) writes a synthetic tree under tmp_path."""

    def make(name: str = "data", **kwargs) -> Path:
        return write_synthetic_data(tmp_path / name, **kwargs)

    return make


@pytest.fixture
def synthetic_data(make_data) -> Path:
    """A default synthetic data/ tree: gammas 1.0, 0.5, 0.1; seeds 0-2; 300-episode budget;
    baselines paper, pole-and-cart, lqr; eval files for 1.0 and 0.5 only."""
    return make_data()


@pytest.fixture
def paper_dir(tmp_path: Path) -> Path:
    """A copy of the repository's paper/published.yaml and paper/templates/ in tmp_path."""
    d = tmp_path / "paper"
    (d / "templates").mkdir(parents=True)
    shutil.copy(REPO / "paper" / "published.yaml", d / "published.yaml")
    for t in (REPO / "paper" / "templates").glob("*.j2"):
        shutil.copy(t, d / "templates" / t.name)
    return d


def assert_usage_error(result, *needles: str) -> None:
    """A CLI result is bad input as promised: exit 2 and one line on stderr naming each needle."""
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


# --- data/leader/<config>/ -----------------------------------------------------------------

LEADER_ALGORITHM = {"leaderboard": "dqn", "zoo": "dqn", "ppo": "ppo", "reference": "reinforce"}


def leader_curve(solved_at: int | None, episodes: int = 0) -> list[int]:
    """A crafted curve: 10-step episodes, then (solved_at given) perfect ones until Gym's rule
    holds, which is then after `solved_at` + 100 episodes with solved_gym = solved_at - 2 (two
    10-step episodes fit into a window averaging >= 195); without it `episodes` 10-step ones."""
    if solved_at is None:
        return [10] * episodes
    return [10] * solved_at + [CAP] * (GYM_WINDOW - 2)


def write_leader_config(root: Path, config: str, curves: Mapping[int, Sequence[int]], seconds: Mapping[int, float],
                        *, budget: int) -> Path:
    """Write <root>/leader/<config>/ (summary.json, curves.csv, wall.csv, timing.json) in the
    leader stage's formats: a curve that meets Gym's rule stops there (stopped gym), any other
    is censored at the budget (max_steps for SB3: `budget` steps; max_episodes for the
    reference loop: its curve must then be `budget` episodes long)."""
    sb3 = config != "reference"
    seeds, rows, wall = {}, [], []
    for s, steps in sorted(curves.items()):
        arr = np.asarray(steps)
        info = _summary_seed(arr, "max_steps" if sb3 else "max_episodes")
        if info.solved_gym is not None:
            arr = arr[: info.solved_gym + GYM_WINDOW]
            info = _summary_seed(arr, "gym")
        seeds[str(s)] = info
        rows += [[s, i + 1, int(v)] for i, v in enumerate(arr)]
        wall += [[s, i + 1, int(round(seconds[s] * 1000 * (i + 1) / arr.size))] for i in range(arr.size)]
    d = Path(root) / "leader" / config
    F.write(d / F.SUMMARY_NAME, F.LeaderSummary(
        config=config, algorithm=LEADER_ALGORITHM[config], env_id="CartPole-v0", gamma=1.0 if not sb3 else 0.99,
        hyperparameters={}, source="synthetic", budget=budget, budget_unit="steps" if sb3 else "episodes",
        versions={"python": "3.12.0"}, threads=1, seeds=seeds))
    F.write(d / F.TIMING_NAME, F.LeaderTiming(
        per_seed={str(s): F.LeaderSeedTiming(train_seconds=float(seconds[s]), eval_seconds=0.0) for s in curves},
        threads=1, workers=2, load_average=[0.0, 0.0, 0.0]))
    write_csv_atomic(d / F.CURVES_NAME, F.CURVES_HEADER, rows)
    write_csv_atomic(d / F.WALL_NAME, F.WALL_HEADER, wall)
    return d


@pytest.fixture
def every_episode(monkeypatch):
    """Training reports progress (and polls for a signal) after every episode: the compiled
    backend's blocks (batch.Batch.advance) hold one episode each. For tests that stop
    a run at a given episode; results never depend on the block size."""
    from cpreplicate.engine import batch

    monkeypatch.setattr(batch, "BLOCK_EPISODES", 1)


@pytest.fixture
def slow_episodes(monkeypatch):
    """Every episode takes at least 2 ms, one block an episode: a run of a few hundred
    episodes is surely under way when a test stops or kills it, however fast the machine.
    Forked local workers inherit the patch; nothing about the results changes."""
    import time

    from cpreplicate.engine import batch

    monkeypatch.setattr(batch, "BLOCK_EPISODES", 1)
    advance = batch.Batch.advance

    def slow(self, params):
        time.sleep(0.002)
        advance(self, params)

    monkeypatch.setattr(batch.Batch, "advance", slow)


def pytest_collection_modifyitems(config, items):
    """The tests on the two-node Ray cluster run on one xdist worker (tasks.py runs the suite
    with --dist loadgroup), so the session starts one cluster, not one per worker."""
    for item in items:
        if "ray_cluster" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("ray"))


@pytest.fixture(scope="session")
def ray_cluster():
    """A two-node `ray.cluster_utils.Cluster` (a head and a worker node of one CPU each),
    standing for a real cluster; fast failure detection, for the tests that kill a node
    (they add one back)."""
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 1, "include_dashboard": False,
        "_system_config": {"health_check_period_ms": 500, "health_check_failure_threshold": 3,
                           "health_check_initial_delay_ms": 0},
    })  # fmt: skip
    c.add_node(num_cpus=1)
    c.wait_for_nodes()
    yield c
    c.shutdown()


@pytest.fixture
def on_ray_cluster(ray_cluster, monkeypatch):
    """RAY_ADDRESS naming the two-node cluster, as a user sets it."""
    monkeypatch.setenv("RAY_ADDRESS", ray_cluster.address)
    return ray_cluster
