"""params.yaml: one block per pipeline stage, validated with pydantic.

Unknown keys are rejected, types are strict (`true` is not the integer 1, "10" is not a
number) and floats must be finite, and every error names the offending key, so a typo in
params.yaml fails loudly instead of silently falling back to a default. Each field's
docstring is its documentation: `--help`, the report's table of choices and this file all
show the same text.
"""

from __future__ import annotations

import numbers
import re
from collections import Counter
from pathlib import Path
from typing import Annotated, Collection, Iterable, Literal, Sized, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from cpreplicate.dataio.yamlfile import quote, read_yaml_file
from cpreplicate.errors import BadInput

# Each vocabulary is a Literal, defined once; its tuple of names is derived from it.
ControllerName = Literal["paper", "pole-and-cart", "lqr"]
CONTROLLER_NAMES: tuple[ControllerName, ...] = get_args(ControllerName)
EvalMode = Literal["sample", "greedy"]
EVAL_MODES: tuple[EvalMode, ...] = get_args(EvalMode)
"""Evaluation modes: sample acts as the stochastic policy does (the paper); greedy takes the
likelier action."""
DEFAULT_PARAMS = Path("params.yaml")


def check_gamma(gamma: float, what: str = "gamma") -> float:
    """The one rule for a discount factor: a finite number in [0, 1]. Raises BadInput."""
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 <= gamma <= 1.0:
        raise BadInput(f"{what} {gamma!r} is outside [0, 1]; gamma must be a number in [0, 1]")
    return float(gamma)


# A training run keeps its finished learners' curves and final parameters in memory until
# its outputs are written, and writes one directory per seed (cpreplicate.reinforce): this
# bounds both. Larger studies split their seeds over several runs.
MAX_SEEDS = 10_000
# Bounds on every number that sizes the work or the memory of a stage, so that a typo is
# one line (exit 2) before any work, never a segfault, an OverflowError or hours of work.
MAX_SEED = 2**32 - 1
"""The largest seed: every stream takes it (numpy's SeedSequence takes any size, but
curves.csv holds 64-bit integers and torch.manual_seed 64-bit seeds)."""
MAX_THREADS = 256  # torch/BLAS threads: more exhausts the process limit (issue 19: a segfault)
MAX_WORKERS = 256  # worker processes or concurrent Ray tasks
MAX_TRIALS = 10_000  # evaluation or baseline episodes per policy (100 in the paper)
MAX_EPISODES = 1_000_000  # episodes of a sensitivity or reference run, a checkpoint interval, a window
# (train.max_episodes is not bounded: reinforce.plan_chunks keeps any budget within memory)
MAX_STEPS_BUDGET = 10_000_000  # environment steps per SB3 run, and its replay memory
MAX_HIDDEN = 4_096  # units of one hidden layer of an SB3 network


def check_seeds(seeds: Iterable[int], what: str = "") -> list[int]:
    """The one rule for a run's seeds (params.yaml, --seeds and `reinforce.train` alike):
    1 to MAX_SEEDS integers >= 0, each once. Returns them sorted; BadInput (one line,
    prefixed by `what`) otherwise. A repeated seed would train the same learner twice."""
    pre = f"{what}: " if what else ""
    if isinstance(seeds, Sized) and len(seeds) > MAX_SEEDS:  # before a huge list exists
        raise BadInput(f"{pre}{len(seeds)} seeds given; at most {MAX_SEEDS} seeds per run (split the set over several runs)")
    seeds = list(seeds)
    if not seeds:
        raise BadInput(f"{pre}no seeds given; give at least one seed (an integer >= 0)")
    if len(seeds) > MAX_SEEDS:
        raise BadInput(f"{pre}{len(seeds)} seeds given; at most {MAX_SEEDS} seeds per run (split the set over several runs)")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, numbers.Integral) or not 0 <= s <= MAX_SEED:
            raise BadInput(f"{pre}seed {s!r} is not allowed; seeds are integers >= 0 and at most {MAX_SEED}")
    repeated = sorted(s for s, count in Counter(int(s) for s in seeds).items() if count > 1)
    if repeated:
        shown = ", ".join(map(str, repeated[:10])) + (", ..." if len(repeated) > 10 else "")
        raise BadInput(f"{pre}seeds given more than once: {shown}; each seed may appear once")
    return sorted(int(s) for s in seeds)


def gamma_dirname(gamma: float) -> str:
    """`gamma-1.0`, `gamma-0.99`: the float as Python writes it, as in params.yaml."""
    return f"gamma-{float(gamma)!r}"


StopRule = Literal["gym", "ema", "ema-2017", "perfect-100"]
STOP_RULES: tuple[StopRule, ...] = get_args(StopRule)
"""The stop rules a learner's run records (reinforce.RuleState): the first episode at which
each fires, and with stop none or all a snapshot of the policy then."""


class _Block(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False,
                              use_attribute_docstrings=True)


class BaselineParams(_Block):
    """`baseline:` block."""

    controllers: list[ControllerName] = list(CONTROLLER_NAMES)
    """Controllers the baseline stage evaluates."""
    trials: int = Field(100, ge=1, le=MAX_TRIALS)
    """Episodes per controller (the paper used 100; params.yaml takes 1,000, enough for the mean's interval to tell 194 from Gym's 195 and to estimate how often a fresh 100-trial evaluation passes)."""
    seed: int = Field(0, ge=0, le=MAX_SEED)
    """Base seed; trial i resets CartPole-v0 with a seed derived from (seed, i)."""


class TrainParams(_Block):
    """`train:` block. Every choice the paper leaves open is a field here."""

    gammas: list[float] = [1.0, 0.99, 0.95, 0.9, 0.75, 0.5, 0.25, 0.1]
    """Discount factors the pipeline trains (Figure 4's high gammas, Figure 5's 0.25, 0.1)."""
    seeds: list[int] = list(range(20))
    """Learner seeds every gamma trains; each seed fixes its initial network, reset and
    sampling streams, so seed s is the same initial network at every gamma (paired)."""
    gamma1_seeds: int = Field(40, ge=1, le=MAX_SEEDS)
    """Seeds at gamma = 1 (the paper's headline run, whose single-run claims need a
    distribution-free 95% prediction interval: n >= 39): train.seeds plus the next unused
    integers above them, so they are a superset of every other gamma's (a value below
    len(train.seeds) means train.seeds only)."""
    optimizer: Literal["adam", "sgd"] = "adam"
    """Optimizer (the PyTorch example the paper's network matches used Adam)."""
    lr: float = Field(1e-2, gt=0)
    """Learning rate alpha of Eq. 7."""
    normalize_returns: bool = True
    """Standardise each episode's G_t to zero mean, unit std (PyTorch example); not in Algorithm 2."""
    dropout: float = Field(0.0, ge=0.0, lt=1.0)
    """Dropout after the hidden layer; 0 as in the paper."""
    max_episodes: int = Field(10_000, ge=1)
    """Episode budget per learner (the length of the paper's Figure 5 runs)."""
    discount_weights: bool = False
    """Weight step t's term of Eq. 23 by gamma^t, as the policy-gradient theorem has it
    (the PyTorch example, and so the default, leave it out)."""
    stop: Literal[StopRule, "none", "all"] = "gym"
    """When a learner stops learning: gym (trailing 100-episode mean >= 195, the rule the
    paper cites as "solved"), ema (running reward 0.05 R + 0.95 running, from 10, > 195; the
    PyTorch example's rule in February 2019), ema-2017 (running = 0.99 running + 0.01 t with
    t = steps - 1, from 10, > 195; the example's rule from 2017), perfect-100 (100
    consecutive 200-step episodes); none (always the full max_episodes) and all (once every
    one of those rules has fired) also save each rule's policy when it first fires."""
    threads: int = Field(1, ge=1, le=MAX_THREADS)
    """torch/BLAS threads. 1 is fastest for a 4-128-2 network and keeps results bit-stable."""
    checkpoint_every: int = Field(500, ge=1, le=MAX_EPISODES)
    """Write a resumable checkpoint every this many episodes."""
    backend: Literal["compiled", "torch", "numpy"] = "compiled"
    """Gradient of Eq. 23 and the optimizer step: compiled (numba kernels in a fixed order,
    bit-identical on every CPU: the default), torch (autograd and torch.optim, whose kernels
    pick their arithmetic by CPU), or numpy (the hand-written backprop of Algorithm 1, with
    torch.optim). Only compiled gives the same files on every machine."""
    dtype: Literal["float32", "float64"] = "float32"
    """Floating point type of the policy (float32 is PyTorch's default)."""
    executor: Literal["local", "ray"] = "local"
    """Where the learners train, in shards of seeds whose results are exactly the
    one-process results: local (worker processes on this machine's available cores, one
    process when there is one core) or ray (Ray tasks on the cluster RAY_ADDRESS names, or
    a local Ray instance when it is unset; needs the cluster extra). Never changes a result."""
    workers: int | None = Field(None, ge=1, le=MAX_WORKERS)
    """Processes (local) or concurrent Ray tasks (ray) at most; unset: every available core
    (local) or every CPU of the Ray cluster, divided by threads. Never changes a result."""

    @field_validator("gammas")
    @classmethod
    def _gammas_in_range(cls, v: list[float]) -> list[float]:
        for g in v:
            try:
                check_gamma(g)
            except BadInput as exc:
                raise ValueError(str(exc)) from None
        return v

    @field_validator("seeds")
    @classmethod
    def _seeds_once_each(cls, v: list[int]) -> list[int]:
        try:
            check_seeds(v)  # params keep their order; a run trains them sorted
        except BadInput as exc:
            raise ValueError(str(exc)) from None
        return v

    def seeds_for(self, gamma: float) -> list[int]:
        """The seeds `cpreplicate train --gamma G` trains by default, sorted: train.seeds, and
        at gamma = 1 as many more (the next unused integers above them) as gamma1_seeds asks."""
        return _with_gamma1(self.seeds, self.gamma1_seeds, gamma)


def _with_gamma1(seeds: Iterable[int], gamma1_seeds: int, gamma: float) -> list[int]:
    """`seeds` sorted, and at gamma = 1 the next unused integers above them up to `gamma1_seeds`."""
    own = sorted(seeds)
    if float(gamma) != 1.0 or gamma1_seeds <= len(own):
        return own
    extra: list[int] = []
    s = own[-1] + 1
    while len(own) + len(extra) < gamma1_seeds:
        extra.append(s)
        s += 1
    return own + extra


class EvaluateParams(_Block):
    """`evaluate:` block."""

    trials: int = Field(100, ge=1, le=MAX_TRIALS)
    """Evaluation episodes per seed and mode (the paper's 100 trials)."""
    mode: Literal[EvalMode, "both"] = "both"
    """sample: act as the stochastic policy does (the paper); greedy: the likelier action."""
    seed: int = Field(0, ge=0, le=MAX_SEED)
    """Base seed of the evaluation environments (disjoint from every training stream)."""


class FiguresParams(_Block):
    """`figures:` block."""

    window: int = Field(10, ge=1, le=MAX_EPISODES)
    """Simple moving average window of the learning curves (the paper's 10)."""


class ReportParams(_Block):
    """`report:` block."""

    confidence: float = Field(0.95, gt=0, lt=1)
    """Confidence level of every interval the verdicts use; 1 - confidence is their tests' alpha."""
    reference_timing: str = "paper/reference_timing.json"
    """The paper-style reference loop's time per step on this machine (written by
    benchmarks/reference_timing.py), which normalises the paper's wall time."""
    published: str = "paper/published.yaml"
    """The paper's numbers and claims, each with the check that decides it (read by the report
    and the sensitivity study)."""
    fresh_seeds: list[int] = list(range(40, 60))
    """The fresh seed set (issue 21, item 7): seeds the train-fresh and evaluate-fresh stages
    train and evaluate at every gamma (data/fresh/), with the train block's settings, disjoint
    from train.seeds at every gamma; each population verdict must hold on it too. Seeds
    40-59: at gamma = 1 train.gamma1_seeds takes 0-39, and the set must be the same at every
    gamma, so the paired comparisons across gammas pair its seeds as they pair the first set's."""
    fresh_gamma1_seeds: int = Field(40, ge=1, le=MAX_SEEDS)
    """Fresh seeds at gamma = 1, as train.gamma1_seeds: fresh_seeds plus the next unused integers
    above them (40-79), as many as the first set has there."""
    stability_resamples: int = Field(200, ge=1, le=100_000)
    """Seed-bootstrap resamples of each population verdict: the first set's seeds drawn with
    replacement, jointly across gammas (a seed keeps its pairing), the verdict recomputed on each."""
    stability_seed: int = Field(0, ge=0, le=MAX_SEED)
    """Seed of those resamples (the report is bit-identical run to run)."""

    @field_validator("fresh_seeds")
    @classmethod
    def _fresh_once_each(cls, v: list[int]) -> list[int]:
        try:
            check_seeds(v)
        except BadInput as exc:
            raise ValueError(str(exc)) from None
        return v

    def fresh_seeds_for(self, train: TrainParams, gamma: float) -> list[int]:
        """The fresh seeds at `gamma`, sorted; BadInput if one is also a first-set seed there
        (train.seeds_for): a fresh set must be disjoint from the first."""
        fresh = _with_gamma1(self.fresh_seeds, self.fresh_gamma1_seeds, gamma)
        both = sorted(set(fresh) & set(train.seeds_for(gamma)))
        if both:
            raise BadInput(f"report.fresh_seeds: seed{'s' if len(both) > 1 else ''} {', '.join(map(str, both[:5]))} "
                           f"{'are' if len(both) > 1 else 'is'} also trained by train.seeds at gamma {float(gamma)!r}; "
                           "the fresh set must be disjoint from the first at every gamma")
        return fresh


LeaderConfig = Literal["leaderboard", "zoo", "ppo"]
LEADER_CONFIGS: tuple[LeaderConfig, ...] = get_args(LeaderConfig)
"""The leader stage's configurations: the Gym leaderboard's DQN as far as it is published,
rl-baselines3-zoo's tuned CartPole DQN, and SB3's PPO with its defaults."""
ZOO_SOURCE = ("DLR-RM/rl-baselines3-zoo hyperparams/dqn.yml, entry CartPole-v1 (the file has no CartPole-v0 "
              "entry), at commit 22e3ff2450fd92033f7f032915e1f64894a09584")
ZOO_PPO_SOURCE = ("DLR-RM/rl-baselines3-zoo hyperparams/ppo.yml, entry CartPole-v1 (n_timesteps only), "
                  "at commit 22e3ff2450fd92033f7f032915e1f64894a09584")


class DQNConfig(_Block):
    """One stable-baselines3 DQN configuration (`leader.leaderboard:`, `leader.zoo:`); the
    fields are DQN's constructor arguments of the same name, plus the step budget."""

    total_timesteps: int = Field(50_000, ge=1, le=MAX_STEPS_BUDGET)
    """Step budget per seed: a run that has not met Gym's rule after this many environment steps is censored."""
    net_arch: list[Annotated[int, Field(ge=1, le=MAX_HIDDEN)]] = Field([64, 64], min_length=1, max_length=8)
    """Hidden layer sizes of the Q-network (ReLU, SB3's default activation)."""
    learning_rate: float = Field(1e-4, gt=0)
    """Adam's learning rate (Adam is SB3's default optimizer)."""
    buffer_size: int = Field(1_000_000, ge=1, le=MAX_STEPS_BUDGET)
    """Replay memory, in transitions."""
    learning_starts: int = Field(100, ge=0, le=MAX_STEPS_BUDGET)
    """Environment steps before the first gradient step."""
    batch_size: int = Field(32, ge=1, le=MAX_STEPS_BUDGET)
    """Transitions per gradient step."""
    tau: float = Field(1.0, gt=0, le=1)
    """Target network update coefficient (1: hard copy)."""
    gamma: float = Field(0.99, ge=0, le=1)
    """Discount factor."""
    train_freq: int = Field(4, ge=1, le=MAX_STEPS_BUDGET)
    """Environment steps between rounds of gradient steps."""
    gradient_steps: int = Field(1, ge=1, le=MAX_STEPS_BUDGET)
    """Gradient steps per round."""
    target_update_interval: int = Field(10_000, ge=1, le=MAX_STEPS_BUDGET)
    """Environment steps between target network updates."""
    exploration_fraction: float = Field(0.1, gt=0, le=1)
    """Share of total_timesteps over which epsilon falls linearly from its initial to its final value."""
    exploration_initial_eps: float = Field(1.0, ge=0, le=1)
    """Epsilon at the start."""
    exploration_final_eps: float = Field(0.05, ge=0, le=1)
    """Epsilon after the decay (training episodes, which Gym's rule scores, keep exploring at this rate)."""
    max_grad_norm: float = Field(10.0, gt=0)
    """Gradient clipping norm."""


class PPOConfig(_Block):
    """The stable-baselines3 PPO configuration (`leader.ppo:`): PPO's constructor arguments
    of the same name (defaults: SB3's own), plus the step budget."""

    total_timesteps: int = Field(100_000, ge=1, le=MAX_STEPS_BUDGET)
    """Step budget per seed (zoo's CartPole-v1 PPO n_timesteps); a run that has not met Gym's rule by then is censored."""
    learning_rate: float = Field(3e-4, gt=0)
    """Adam's learning rate."""
    n_steps: int = Field(2048, ge=2, le=MAX_STEPS_BUDGET)
    """Environment steps per rollout."""
    batch_size: int = Field(64, ge=2, le=MAX_STEPS_BUDGET)
    """Minibatch size."""
    n_epochs: int = Field(10, ge=1, le=10_000)
    """Epochs over each rollout."""
    gamma: float = Field(0.99, ge=0, le=1)
    """Discount factor."""
    gae_lambda: float = Field(0.95, ge=0, le=1)
    """GAE lambda."""
    clip_range: float = Field(0.2, gt=0)
    """PPO's clipping parameter."""
    ent_coef: float = Field(0.0, ge=0)
    """Entropy coefficient."""
    vf_coef: float = Field(0.5, ge=0)
    """Value loss coefficient."""
    max_grad_norm: float = Field(0.5, gt=0)
    """Gradient clipping norm."""


def _with_defaults(name: str, base: type[_Block], doc: str, **defaults) -> type[_Block]:
    """A subclass of `base` with other defaults (constraints and docs kept), so that a
    params.yaml giving only some keys of `leader.zoo:` keeps zoo's values for the others."""
    from pydantic import create_model
    from pydantic.fields import FieldInfo

    fields = {k: (base.model_fields[k].annotation, FieldInfo.merge_field_infos(base.model_fields[k], default=v))
              for k, v in defaults.items()}
    return create_model(name, __base__=base, __doc__=doc, **fields)  # type: ignore[call-overload]  # fields built at run time


# The Gym leaderboard entry (docs/sources.md): 16-16 ReLU, Adam 1e-3, gamma 0.99,
# replay 1,000. Everything else is unknown: SB3's DQN defaults where they fit a 1,000-step
# memory (batch 32, learning_starts 100, train_freq 4, epsilon 1 -> 0.05 over 10% of the
# budget, gradient clipping 10); no budget is published for the entry: 200,000 steps, chosen
# by a pilot on seeds 100-101 (benchmarks/leader_pilot.json), whose runs met Gym's rule at about
# 146,000 steps (a run stops when the rule fires, so the budget censors only the slower ones). The target network is copied every 500 steps, the default
# of the DQN reference implementation of the entry's time (BASELINES_DQN_SOURCE), not
# SB3's 10,000 (five copies in the whole budget). An earlier choice, every 100 steps, made
# the Q-values diverge (past 400 by step 5,000 and about 1e5 by the end, where no policy is
# worth more than 1 / (1 - gamma) = 100) in every seed: tests/test_leader.py checks the bound.
BASELINES_DQN_SOURCE = ("OpenAI baselines deepq.learn's target_network_update_freq=500 "
                        "(baselines/deepq/simple.py at commit 2dd7d307d7d163a02b37c87c62b7949af02d99ad, 2017)")
LeaderboardDQN = _with_defaults(
    "LeaderboardDQN", DQNConfig, "`leader.leaderboard:` (defaults: the entry's published setup and documented choices).",
    total_timesteps=200_000, net_arch=[16, 16], learning_rate=1e-3, buffer_size=1_000, learning_starts=100,
    batch_size=32, gamma=0.99, train_freq=4, gradient_steps=1, target_update_interval=500,
    exploration_fraction=0.1, exploration_final_eps=0.05)
# rl-baselines3-zoo's tuned CartPole DQN (ZOO_SOURCE), budget = its n_timesteps.
ZooDQN = _with_defaults(
    "ZooDQN", DQNConfig, "`leader.zoo:` (defaults: rl-baselines3-zoo's tuned CartPole DQN).",
    total_timesteps=50_000, net_arch=[256, 256], learning_rate=2.3e-3, buffer_size=100_000, learning_starts=1_000,
    batch_size=64, gamma=0.99, train_freq=256, gradient_steps=128, target_update_interval=10,
    exploration_fraction=0.16, exploration_final_eps=0.04)


class LeaderParams(_Block):
    """`leader:` block: the Gym leaderboard's DQN, zoo's DQN and PPO beside REINFORCE."""

    configs: list[LeaderConfig] = list(LEADER_CONFIGS)
    """Configurations the leader stage trains (leaderboard, zoo, ppo)."""
    n_seeds: int = Field(10, ge=1, le=MAX_SEEDS)
    """Seeds per configuration: the first n_seeds of train.seeds (REINFORCE's seeds)."""
    executor: Literal["local", "ray"] = "local"
    """Where the runs go: local (worker processes on this machine) or ray (Ray tasks on RAY_ADDRESS's cluster); never changes a result."""
    workers: int = Field(2, ge=1, le=MAX_WORKERS)
    """Worker processes, or Ray tasks at once (one run each at a time, torch threads 1)."""
    reference_seeds: int = Field(10, ge=0, le=MAX_SEEDS)
    """Seeds (the first of train.seeds) of the paper-style REINFORCE loop run to Gym's rule for the wall-time comparison; 0: none."""
    reference_max_episodes: int = Field(10_000, ge=1, le=MAX_EPISODES)
    """Episode budget of each reference REINFORCE run (censored there): REINFORCE's own train.max_episodes, so that it censors no more of them than REINFORCE's runs are."""
    arithmetic: Literal["native", "pinned"] = "native"
    """torch's kernels for every run: native (this CPU's AVX2/AVX-512 ATen kernels and MKL
    path: the leader outputs are reproducible on CPUs of the same instruction sets only) or
    pinned (ATEN_CPU_CAPABILITY=default and MKL_CBWR=COMPATIBLE before torch loads: the same
    bytes on every x86-64 CPU, but about 2x the stage's time here, zoo's DQN 2.4x)."""
    leaderboard: LeaderboardDQN = LeaderboardDQN()  # type: ignore[valid-type]  # a class create_model makes at import
    """The leaderboard entry's DQN: 16-16 ReLU, Adam 1e-3, gamma 0.99, replay 1,000; the unknowns are documented choices."""
    zoo: ZooDQN = ZooDQN()  # type: ignore[valid-type]  # a class create_model makes at import
    """rl-baselines3-zoo's tuned CartPole DQN hyperparameters."""
    ppo: PPOConfig = PPOConfig()
    """SB3's PPO with its defaults."""

    @field_validator("configs")
    @classmethod
    def _configs_once_each(cls, v: list[str]) -> list[str]:
        if not v:
            raise ValueError("no configurations given; allowed: " + ", ".join(LEADER_CONFIGS))
        if len(set(v)) != len(v):
            raise ValueError("a configuration is listed more than once")
        return v


class CellParams(_Block):
    """One cell of `sensitivity.cells`: the train choices it changes (unset: train's own)."""

    describe: str
    """One line: what this cell changes, and why it is a candidate explanation."""
    optimizer: Literal["adam", "sgd"] | None = None
    """adam or sgd (plain gradient ascent, Eq. 7)."""
    lr: Annotated[float, Field(gt=0)] | Literal["pilot"] | None = None
    """Step size; "pilot": the largest step of `sensitivity.pilot.lrs` at which no pilot seed diverges."""
    scale_lr: bool = False
    """Scale the step at each gamma by 200 / G_max(gamma), G_max = (1 - gamma^200) / (1 - gamma):
    the same step on returns of the same size at every horizon (1 at gamma = 1)."""
    normalize_returns: bool | None = None
    """Standardise each episode's returns (train's default) or use raw G_t as Algorithm 2 writes them."""
    discount_weights: bool | None = None
    """The gamma^t factor of Eq. 23."""
    dtype: Literal["float32", "float64"] | None = None
    """float64 is a negative control: it should change no conclusion."""


class PilotParams(_Block):
    """`sensitivity.pilot:` the short runs that choose the step of cells with `lr: pilot`."""

    lrs: list[float] = [1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5]
    """Candidate steps, tried together; the largest at which no seed diverges is chosen."""
    seeds: list[int] = [100, 101, 102, 103, 104]
    """Pilot seeds, apart from the study's own so the choice is not fitted to its runs."""
    episodes: int = Field(300, ge=50, le=MAX_EPISODES)
    """Episodes per pilot run. A step diverges if a seed's parameters go non-finite or its
    last 50 episodes average fewer than analysis.verdict.COLLAPSE_STEPS steps (a collapsed policy)."""

    @field_validator("seeds")
    @classmethod
    def _seeds_once_each(cls, v: list[int]) -> list[int]:
        try:
            check_seeds(v)
        except BadInput as exc:
            raise ValueError(str(exc)) from None
        return v


DEFAULT_CELLS = {
    "default": CellParams(describe="the train block's choices (Adam 1e-2, standardised returns)"),
    "raw": CellParams(describe="raw returns G_t, as Algorithm 2 writes them", normalize_returns=False),
    "adam-1e-3": CellParams(describe="Adam with a ten times smaller step", lr=1e-3),
    "sgd": CellParams(describe="plain gradient ascent (Eq. 7) on raw returns, the pilot's step",
                      optimizer="sgd", lr="pilot", normalize_returns=False),
    "sgd-scaled": CellParams(describe="sgd with the step scaled by 200 / G_max(gamma)",
                             optimizer="sgd", lr="pilot", normalize_returns=False, scale_lr=True),
    "discount-weights": CellParams(describe="the gamma^t factor of Eq. 23", discount_weights=True),
    "float64": CellParams(describe="negative control: float64 arithmetic", dtype="float64"),
}


class SensitivityParams(_Block):
    """`sensitivity:` block: the grid of cells over the choices the paper left open."""

    cells: dict[str, CellParams] = DEFAULT_CELLS
    """Named cells; each trains `seeds` seeds at gamma = 1 (and every gamma if swept)."""
    default: str = "default"
    """The cell that is the train block's own choices (the others are compared with it)."""
    seeds: int = Field(20, ge=2, le=MAX_SEEDS)
    """Seeds 0..seeds-1 per cell at gamma = 1."""
    sweep: list[str] = ["default", "sgd", "sgd-scaled", "discount-weights"]
    """Cells trained at every train.gamma (the best cell at gamma = 1 is added). A cell that
    changes only what gamma = 1 cannot show (the gamma^t factor, the scale-matched step)
    must be swept to be tested at all."""
    sweep_seeds: int = Field(10, ge=2, le=MAX_SEEDS)
    """Seeds 0..sweep_seeds-1 per swept cell at each gamma (paired across gammas)."""
    max_episodes: int = Field(10_000, ge=1, le=MAX_EPISODES)
    """Episode budget per learner; a learner stops earlier once every stop rule has fired."""
    pilot: PilotParams = PilotParams()
    """How the step of `lr: pilot` cells is chosen."""
    control: str | None = None
    """The negative control cell (float64): its difference from `default` is the noise floor, below
    which a difference explains nothing (null: none, a floor of 0)."""
    fresh_seeds: int = Field(20, ge=2, le=MAX_SEEDS)
    """Once the winning (cell, rule) is known, it and the default cell train seeds
    seeds..seeds+fresh_seeds-1 at gamma = 1, which confirm the winner or not."""
    resamples: int = Field(1000, ge=1, le=100_000)
    """Paired bootstrap resamples of the seeds."""
    bootstrap_seed: int = Field(20190501, ge=0)
    """Seed of the bootstrap's numpy Generator."""
    min_effect: float = Field(0.25, gt=0.0, le=1.0)
    """A claim hinges on a choice that moves its outcome share by at least this (and beyond the noise floor)."""
    executor: Literal["local", "ray"] = "local"
    """Where the study's learners train: local (worker processes on this machine) or ray (Ray tasks on RAY_ADDRESS's cluster), as train.executor; never changes a result."""
    workers: int | None = Field(None, ge=1, le=MAX_WORKERS)
    """Processes (local) or concurrent Ray tasks (ray) at most; unset: every core or cluster CPU, as train.workers. Never changes a result."""

    @model_validator(mode="after")
    def _names(self) -> "SensitivityParams":
        for name in self.cells:
            if not re.fullmatch(r"[a-z0-9][a-z0-9.-]*", name):
                raise ValueError(f"cell name {name!r} is not allowed; use lower-case letters, digits, '.' and '-'")
        unknown = [c for c in [self.default, *self.sweep, *([self.control] if self.control else [])] if c not in self.cells]
        if unknown:
            raise ValueError(f"cell {unknown[0]!r} is not in cells ({', '.join(self.cells)})")
        return self


class Params(_Block):
    baseline: BaselineParams = BaselineParams()
    train: TrainParams = TrainParams()
    evaluate: EvaluateParams = EvaluateParams()
    figures: FiguresParams = FiguresParams()
    report: ReportParams = ReportParams()
    leader: LeaderParams = LeaderParams()
    sensitivity: SensitivityParams = SensitivityParams()


def _first_error(err: ValidationError, prefix: str, options: Collection[str] = ()) -> str:
    """One line for the first problem: `<prefix>KEY: what is wrong (got VALUE)`; a key in
    `options` came from the command line and is named as its option (`--max-episodes`)."""
    e = err.errors()[0]
    key = ".".join(str(p) for p in e["loc"])
    if e["type"] == "extra_forbidden":
        return f"{prefix}unknown key '{key}'"
    where = "--" + key.replace("_", "-") if e["loc"] and e["loc"][0] in options else f"{prefix}{key}"
    return f"{where}: {e['msg'].removeprefix('Value error, ')} (got {quote(e.get('input'))})"


# params files are read as DVC reads them (ruamel.yaml's safe loader, YAML 1.2), so the
# value a stage runs with is the value `dvc params diff` and `dvc exp run -S` see: `010` is
# 10, `1:30` and `off` are strings, `1e-3` is a float. Before anything is built the file is
# scanned as a stream of events, which bounds what a small file can make the loader do:
# no aliases (a 409-byte "billion laughs" expands to gigabytes), bounded nesting (the
# composer recurses) and bounded scalars (a 5,000-digit integer is no parameter).
def resolve_params_path(path: Path | str | None) -> Path | None:
    """The params file to read: `path` if given (it must then exist), else params.yaml when
    there is one, else None (all defaults)."""
    if path is None:
        return DEFAULT_PARAMS if DEFAULT_PARAMS.is_file() else None
    path = Path(path)
    if not path.exists():
        raise BadInput(f"--params {path} does not exist; give an existing params.yaml")
    if not path.is_file():
        raise BadInput(f"--params {path} is not a file; give a params.yaml file")
    return path


def load_params(path: Path | str | None = None) -> Params:
    """Read and validate a params file (see `resolve_params_path`; None and no params.yaml
    here means all defaults). Every problem is one BadInput line naming the file."""
    path = resolve_params_path(path)
    if path is None:
        return Params()
    raw = read_yaml_file(path, "params files") or {}
    if not isinstance(raw, dict):
        raise BadInput(f"{path}: expected a mapping of stage blocks, got {type(raw).__name__}")
    try:
        return Params.model_validate(raw)
    except ValidationError as exc:
        raise BadInput(_first_error(exc, f"{path}: ")) from exc


def validate_block(model: type[_Block], values: dict, where: str, options: Collection[str] = ()) -> _Block:
    """Validate a block built from params plus command-line overrides (the keys `options`),
    naming the bad key, or the option a bad value came from."""
    try:
        return model.model_validate(values)
    except ValidationError as exc:
        raise BadInput(_first_error(exc, f"{where}.", options)) from exc
