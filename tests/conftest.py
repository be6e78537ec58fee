"""Shared fixtures: a small, deterministic fake data/ tree in the formats of docs/formats.md."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
import pytest

from cpreplicate.files import write_csv_atomic, write_json_atomic
from cpreplicate.stats import across_seeds, describe

REPO = Path(__file__).resolve().parents[1]
CAP = 200  # CartPole-v0's episode cap (the fake curves are clipped to it)

# gamma -> (episode around which the fake learner reaches the cap, or None: never learns)
DEFAULT_LEARN_AT = {1.0: 40, 0.5: 90, 0.1: None}
DEFAULT_BASELINE = {"paper": 185.0, "pole-and-cart": 199.0, "lqr": 200.0}


def _curve(rng: np.random.Generator, learn_at: int | None, episodes: int) -> np.ndarray:
    ep = np.arange(1, episodes + 1)
    if learn_at is None:
        return np.clip(rng.integers(8, 16, size=episodes), 1, CAP)
    level = 15 + (CAP - 15) / (1 + np.exp(-(ep - learn_at) / (learn_at / 8)))
    noise = rng.normal(0, 4, size=episodes)
    return np.clip(np.rint(level + noise), 1, CAP).astype(int)


def _summary_seed(steps: np.ndarray, max_episodes: int) -> dict:
    means = [steps[i : i + 100].mean() for i in range(0, max(0, steps.size - 99))]
    solved_gym = next((i for i, m in enumerate(means) if m >= 195), None)
    running, solved_ema = 10.0, None
    for i, r in enumerate(steps, start=1):
        running = 0.05 * r + 0.95 * running
        if solved_ema is None and running > 195:
            solved_ema = i
    perfect = np.flatnonzero(steps >= CAP)
    return {
        "episodes": int(steps.size),
        "solved_gym": solved_gym,
        "solved_ema": solved_ema,
        "first_perfect": int(perfect[0]) + 1 if perfect.size else None,
        "env_steps": int(steps.sum()),
        "stopped": "max_episodes" if steps.size >= max_episodes else "ema",
    }


def write_synthetic_data(
    root: Path,
    *,
    learn_at: Mapping[float, int | None] = DEFAULT_LEARN_AT,
    seeds: Sequence[int] = (0, 1, 2),
    episodes: int = 300,
    baseline_means: Mapping[str, float] = DEFAULT_BASELINE,
    eval_gammas: Sequence[float] | None = None,
    eval_means: Mapping[float, float] | None = None,
    seconds_per_episode: float = 0.05,
    trials: int = 100,
) -> Path:
    """Write <root>/baseline, <root>/train, <root>/eval; return root.

    eval_gammas: gammas that get an eval file (default: all that learn); eval_means
    overrides the evaluation level per gamma (default: the cap for learners)."""
    rng = np.random.default_rng(12345)
    root = Path(root)
    for ctrl, mean in baseline_means.items():
        ret = np.clip(np.rint(rng.normal(mean, 4.0, size=trials)), 1, CAP).astype(int)
        d = root / "baseline" / ctrl
        write_csv_atomic(d / "returns.csv", ["trial", "env_seed", "return"],
                         [[i, 1000 + i, int(r)] for i, r in enumerate(ret)])
        m = describe(ret)
        write_json_atomic(d / "metrics.json", {
            "controller": ctrl, "trials": trials, "seed": 0, **m,
            "perfect_fraction": float(np.mean(ret >= CAP)), "gym_error": m["std"] / 9,
            "solved": bool(m["mean"] >= 195)})
    if eval_gammas is None:
        eval_gammas = [g for g, a in learn_at.items() if a is not None]
    for g, at in learn_at.items():
        d = root / "train" / f"gamma-{float(g)!r}"
        rows, seeds_info, per_seed_time = [], {}, {}
        for s in seeds:
            full = _curve(rng, None if at is None else at + 15 * s, episodes)
            info = _summary_seed(full, episodes)
            if info["solved_gym"] is not None:  # the "gym" stopping rule
                full = full[: info["solved_gym"] + 100]
                info = _summary_seed(full, episodes)
                info["stopped"] = "gym"
            seeds_info[str(s)] = info
            per_seed_time[str(s)] = round(full.size * seconds_per_episode, 3)
            rows += [[s, i + 1, int(v)] for i, v in enumerate(full)]
        write_csv_atomic(d / "curves.csv", ["seed", "episode", "steps"], rows)
        write_json_atomic(d / "summary.json", {
            "gamma": float(g),
            "params": {"gammas": [float(x) for x in learn_at], "seeds": list(seeds), "optimizer": "adam",
                       "lr": 0.01, "normalize_returns": True, "dropout": 0.0, "max_episodes": episodes,
                       "stop": "gym", "threads": 1, "checkpoint_every": 500, "backend": "torch",
                       "dtype": "float32"},
            "versions": {"torch": "2.13.0", "numpy": "2.4.6", "gymnasium": "1.4.0"},
            "threads": 1,
            "seeds": seeds_info,
            "timing": {"wall_seconds": round(sum(per_seed_time.values()), 3),
                       "per_seed_wall_seconds": per_seed_time},
        })
    for g in eval_gammas:
        level = (eval_means or {}).get(g, float(CAP))
        modes = {}
        for mode in ("sample", "greedy"):
            per = {}
            for s in seeds:
                if level >= CAP:
                    ret = np.full(trials, CAP)
                else:
                    ret = np.clip(np.rint(rng.normal(level, 5.0, size=trials)), 1, CAP).astype(int)
                per[str(s)] = {**describe(ret), "perfect_fraction": float(np.mean(ret >= CAP)),
                               "returns": [int(x) for x in ret]}
            modes[mode] = {"per_seed": per, "across_seeds": across_seeds([per[str(s)]["mean"] for s in seeds])}
        write_json_atomic(root / "eval" / f"gamma-{float(g)!r}.json", {
            "gamma": float(g), "trials": trials, "seed": 0, "env_seeds": "seed * 1000 + trial", "modes": modes})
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
