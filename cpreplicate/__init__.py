"""cpreplicate: a reproducible replication of "Using the REINFORCE Algorithm to Solve the
Cartpole Problem" (physics baseline, seeded REINFORCE, evaluation, figures, report).

The functions the pipeline's commands call, for a notebook: train two seeds for a few
hundred episodes, evaluate them, and play one policy in Gymnasium's CartPole-v0.

>>> from pathlib import Path
>>> import gymnasium as gym
>>> from cpreplicate import TrainParams, actor, evaluate_run, train
>>> summary = train(0.99, [0, 1], TrainParams(max_episodes=300, workers=1), Path("run"))
>>> result = evaluate_run(Path("run"), trials=10)  # summary.json gives gamma
>>> act = actor(Path("run/seed-0/policy.pt"), mode="greedy")
>>> env = gym.make("CartPole-v0")
>>> obs, _ = env.reset(seed=0)
>>> steps, done = 0, False
>>> while not done:
...     obs, reward, terminated, truncated, _ = env.step(act(obs))
...     steps, done = steps + 1, terminated or truncated
>>> sorted(summary["seeds"]), sorted(result["modes"]), 1 <= steps <= 200
(['0', '1'], ['greedy', 'sample'], True)

`train` writes `run/` as `cpreplicate train` does (seed-N/policy.pt, curves.csv,
summary.json); `evaluate_run` returns (and with `out=` writes) what `cpreplicate
evaluate` does. The names are imported on first use: `import cpreplicate` loads neither
torch nor matplotlib. (They are not called `evaluate` and `baseline`: those are the
stages cpreplicate.stages.evaluate and cpreplicate.stages.baseline.)

- `train(gamma, seeds, params, out)`: REINFORCE, one learner per seed (cpreplicate.engine.reinforce.train)
- `evaluate_run(train_dir, gamma=None, trials=100, mode="both", seed=0, out=None)`: a run's policies
- `evaluate_single(policy, trials=100, mode="both", seed=0, out=None)`: one policy.pt
- `actor(policy, mode="greedy", seed=0)`: obs -> action of a policy.pt; `load_policy(path)`: its arrays
- `run_baseline(controller, trials=100, seed=0, out=None)`: a physics controller ("paper", "lqr", ...)
- `render_figures(data_dir, out_dir, ...)`: the figures of a data directory
- `TrainParams`, `EvaluateParams`, `Params`, `load_params(path)`: the settings (params.yaml's blocks)
"""

from __future__ import annotations

# name -> (module, attribute): imported when first asked for (module __getattr__)
_API = {
    "train": ("cpreplicate.engine.reinforce", "train"),
    "evaluate_run": ("cpreplicate.stages.evaluate", "evaluate_run"),
    "evaluate_single": ("cpreplicate.stages.evaluate", "evaluate_single"),
    "actor": ("cpreplicate.engine.policy", "actor"),
    "load_policy": ("cpreplicate.engine.policy", "load_policy"),
    "run_baseline": ("cpreplicate.stages.baseline", "run_baseline"),
    "render_figures": ("cpreplicate.stages.figures", "render_figures"),
    "TrainParams": ("cpreplicate.dataio.config", "TrainParams"),
    "EvaluateParams": ("cpreplicate.dataio.config", "EvaluateParams"),
    "Params": ("cpreplicate.dataio.config", "Params"),
    "load_params": ("cpreplicate.dataio.config", "load_params"),
    "BadInput": ("cpreplicate.errors", "BadInput"),
}

__all__ = sorted(_API)


def __getattr__(name: str):
    # `__version__` on first use: importlib.metadata costs ~20 ms, and the console script
    # must reach its signal handlers (cpreplicate.__main__) as early as it can
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("cpreplicate")
        except PackageNotFoundError:  # running from a source tree that was never installed
            return "0.0.0+unknown"
    if name in _API:
        import importlib

        module, attr = _API[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value  # once imported, a plain attribute
        return value
    raise AttributeError(f"module 'cpreplicate' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API, "__version__"])
