"""REINFORCE (the paper's Algorithm 2) for many seeds at once, in one process.

Reads top to bottom:
  1. seeds -> each learner's own random streams (init, env resets, action sampling, dropout)
  2. the batched policy: every learner's 4-128-2 network lives in one row of a flat
     parameter matrix, so one compiled call (or one numpy/torch call) serves all learners
  3. `rollout`: one CartPole-v0 episode for every active learner (compiled `_play`)
  4. `update`: Eq. 3 returns, Eq. 23 loss, one optimizer step per learner per episode
  5. `train`: stop rules (and divergence), the input checks, checkpoints, memory-bounded
     chunks of seeds, and the output directory, written whole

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
import csv
import ctypes
import functools
import hashlib
import itertools
import json
import math
import os
import platform
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
from gymnasium.utils import seeding

from cpreplicate.engine import compiled

from cpreplicate.dataio import torchfile
from cpreplicate.engine.backprop import PARAM_SHAPES
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, PERFECT_RUN, SOLVE_THRESHOLD
from cpreplicate.dataio import formats as F
from cpreplicate.dataio.config import STOP_RULES, TrainParams, check_gamma, check_seeds
from cpreplicate.errors import BadInput
from cpreplicate.dataio.files import (TRAIN_RUN, check_own_dir, claim_output_dir, read_regular, remove_leftovers, staged_dir,
                               write_bytes_atomic)
from cpreplicate.signals import InterruptFlag, StageInterrupted

if TYPE_CHECKING:  # the torch and numpy backends import torch when they run, never this module
    import torch
    from torch import nn

HIDDEN = 128
EPS = float(np.finfo(np.float32).eps)  # the PyTorch example's eps in (G - mean) / (std + eps)

# The flat per-learner parameter vector: [W1 (128*4) | b1 (128) | W2 (2*128) | b2 (2) | pad].
# The pad (zeros, zero gradient, so Adam never moves it) makes each learner's row a
# multiple of 16 floats: vectorised kernels then treat every learner's slice alike.
_LAYOUT = tuple(PARAM_SHAPES.items())  # state_dict keys and shapes, in Sequential order
_N_PARAMS = sum(math.prod(s) for _, s in _LAYOUT)  # 898
ROW = -(-_N_PARAMS // 16) * 16  # 912


# --------------------------------------------------------------------------------------
# 1. Seeds and streams
# --------------------------------------------------------------------------------------
def train_env_seed(seed: int) -> int:
    """The gymnasium seed of learner `seed`'s environment: it is reset once with this seed
    and then continues that stream, exactly as ``env.reset(seed=2*seed)`` then
    ``env.reset()`` would. Training env seeds are even; evaluation's are odd."""
    return 2 * seed


@dataclass
class Streams:
    """One learner's random streams; nothing else random touches its run."""

    init_seed: int  # torch.manual_seed for PyTorch's default initialisation
    env: np.random.Generator  # gymnasium's reset generator (uniform(-0.05, 0.05, 4))
    actions: np.random.Generator  # MAX_STEPS uniforms per episode, used or not
    dropout: np.random.Generator  # (MAX_STEPS, 128) uniforms per episode when dropout > 0

    @classmethod
    def for_seed(cls, seed: int) -> "Streams":
        init, act, drop = np.random.SeedSequence(seed).spawn(3)
        env, _ = seeding.np_random(train_env_seed(seed))
        return cls(
            init_seed=int(init.generate_state(1, np.uint64)[0]),
            env=env,
            actions=np.random.Generator(np.random.PCG64(act)),
            dropout=np.random.Generator(np.random.PCG64(drop)),
        )

    def state(self) -> dict:
        return {
            "init_seed": self.init_seed,
            "env": self.env.bit_generator.state,
            "actions": self.actions.bit_generator.state,
            "dropout": self.dropout.bit_generator.state,
        }

    def restore(self, state: dict) -> None:
        self.env.bit_generator.state = state["env"]
        self.actions.bit_generator.state = state["actions"]
        self.dropout.bit_generator.state = state["dropout"]


# --------------------------------------------------------------------------------------
# 2. The policy: Linear(4,128) -> ReLU [-> Dropout] -> Linear(128,2) -> softmax
# --------------------------------------------------------------------------------------
def make_policy(dropout: float = 0.0) -> nn.Sequential:
    """The paper's 4-128-2 network. Dropout (if any) sits after the ReLU; its module has
    no parameters, and `state_dict_of` always exports keys 0.* and 2.* so policy.pt loads
    into the plain three-layer Sequential."""
    from torch import nn

    layers: list[nn.Module] = [nn.Linear(4, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, 2)]
    if dropout > 0:
        layers.insert(2, nn.Dropout(dropout))
    return nn.Sequential(*layers)


def initial_row(init_seed: int) -> np.ndarray:
    """PyTorch's default initialisation of the 4-128-2 network under `init_seed`, as a
    float32 row of the flat layout: `make_policy()` after `torch.manual_seed(init_seed)`,
    as torch's baseline kernels compute it (compiled.initial_params; torch's AVX2 kernels
    fuse a multiply-add there and give other bits, so torch itself is not asked)."""
    return pack({k: v[None] for k, v in compiled.initial_params(init_seed).items()})[0]


def unpack(rows: np.ndarray | torch.Tensor) -> dict:
    """Views W1 (N,128,4), b1 (N,128), W2 (N,2,128), b2 (N,2) into flat rows (N, ROW)."""
    out, start = {}, 0
    for key, shape in _LAYOUT:
        size = math.prod(shape)
        out[key] = rows[:, start : start + size].reshape(rows.shape[0], *shape)
        start += size
    return out


def pack(params: dict) -> np.ndarray:
    """The inverse of `unpack`: batched arrays by state_dict key -> rows (N, ROW), zero-padded."""
    parts = [np.asarray(params[key]).reshape(len(params[key]), -1) for key, _ in _LAYOUT]
    flat = np.concatenate(parts, axis=1)
    rows = np.zeros((flat.shape[0], ROW), dtype=flat.dtype)
    rows[:, : flat.shape[1]] = flat
    return rows


def state_dict_of(row: np.ndarray) -> dict[str, np.ndarray]:
    """One learner's row as a plain float32 state_dict of the three-layer Sequential (arrays
    of its own: torchfile writes them as policy.pt's tensors)."""
    views = unpack(np.asarray(row).reshape(1, -1))
    return {k: np.array(v[0], dtype=np.float32, order="C") for k, v in views.items()}


def log_probs_torch(params: dict, obs: torch.Tensor, actions: torch.Tensor, drop: torch.Tensor | None) -> torch.Tensor:
    """log pi(a_t | s_t) for the padded batch: obs (N,T,4), actions (N,T) -> (N,T).

    With two actions, log softmax(z)[a] = log sigmoid(+-(z_1 - z_0)) (+ for a = 1): the
    same function in fewer autograd nodes."""
    import torch

    h = torch.relu(torch.baddbmm(params["0.bias"][:, None, :], obs, params["0.weight"].transpose(1, 2)))
    if drop is not None:
        h = h * drop
    logits = torch.baddbmm(params["2.bias"][:, None, :], h, params["2.weight"].transpose(1, 2))
    gap = logits[..., 1] - logits[..., 0]
    return torch.nn.functional.logsigmoid(torch.where(actions == 1, gap, -gap))


# --------------------------------------------------------------------------------------
# 3. Rollout: one episode for every active learner, stepping all CartPoles as one array
# --------------------------------------------------------------------------------------
@dataclass
class Episodes:
    """A padded batch of episodes; step t of learner n is real iff mask[n, t]."""

    obs: np.ndarray  # (N, 200, 4) in the policy's dtype (gymnasium's float32 observations)
    actions: np.ndarray  # (N, 200) int64
    mask: np.ndarray  # (N, 200) bool
    drop: np.ndarray | None  # (N, 200, 128) dropout scale (0 or 1/(1-p)) or None
    lengths: np.ndarray  # (N,) steps = return of each episode
    # (N, 200) float64: step t took action 1 iff uniforms[n, t] < P(a=1); kept so a test
    # can check the compiled policy against the differentiated one (not needed to learn)
    uniforms: np.ndarray | None = None
    # the forward pass as the rollout played it (policy dtype): pre-activations (N, 200, 128)
    # and logit gaps (N, 200), real steps only; the compiled gradient starts from them
    pre: np.ndarray | None = None
    gaps: np.ndarray | None = None

    def select(self, which: np.ndarray | slice, t: int) -> "Episodes":
        """Learners `which`, steps 0..t-1 only (t >= their lengths loses nothing)."""
        def cut(arr: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(arr[which, :t])

        return Episodes(cut(self.obs), cut(self.actions), cut(self.mask), None if self.drop is None else cut(self.drop), self.lengths[which])


_play = compiled.play  # the compiled rollout (its home is compiled.py, beside the kernels it calls)


def rollout(rows: np.ndarray, streams: list[Streams], dropout: float, dtype: np.dtype) -> Episodes:
    """Sample one CartPole-v0 episode per learner from its stochastic policy.

    Each learner's environment is reset from its own gymnasium generator and its actions
    drawn from its own stream (a fixed MAX_STEPS uniforms per episode, used or not), then
    `_play` runs every episode in compiled code.
    """
    n = len(streams)
    state0 = np.stack([s.env.uniform(low=-0.05, high=0.05, size=(4,)) for s in streams])  # (N, 4)
    u = np.stack([s.actions.random(MAX_STEPS) for s in streams])  # action 1 iff u < P(a=1)
    drop = np.zeros((0, 0, 0), dtype=dtype)
    if dropout > 0:
        keep = np.stack([s.dropout.random((MAX_STEPS, HIDDEN)) for s in streams]) >= dropout
        drop = (keep / (1.0 - dropout)).astype(dtype)
    obs = np.zeros((n, MAX_STEPS, 4), dtype=np.float32)
    actions = np.zeros((n, MAX_STEPS), dtype=np.int64)
    lengths = np.zeros(n, dtype=np.int64)
    rows = np.ascontiguousarray(rows)
    pre, gaps = np.empty((n, MAX_STEPS, HIDDEN), dtype=rows.dtype), np.empty((n, MAX_STEPS), dtype=rows.dtype)
    _play(rows, state0, u, drop, obs, actions, lengths, pre, gaps)
    mask = np.arange(MAX_STEPS) < lengths[:, None]
    return Episodes(obs.astype(dtype), actions, mask, drop if dropout > 0 else None, lengths, u, pre, gaps)


# --------------------------------------------------------------------------------------
# 4. Update: Eq. 3 returns, Eq. 23 loss, one optimizer step per learner
# --------------------------------------------------------------------------------------
def episode_returns(mask: np.ndarray, gamma: float, normalize: bool, discount_weights: bool = False) -> np.ndarray:
    """G_t of Eq. 3 for reward 1 on every real step (float64, zero on padding), optionally
    standardised per episode as the PyTorch example does: (G - mean) / (std + eps) with
    the unbiased std (std := 0 for a one-step episode), and optionally weighted by gamma^t,
    the factor the policy-gradient theorem puts before step t's term of Eq. 23."""
    # compiled.returns_into: Eq. 3's recursion, and each sum over an episode added in step
    # order whatever the batch (numpy's `sum` adds pairwise when the summed axis is its inner
    # loop, as it is for a batch of one); gamma^t by repeated multiplication.
    out = np.empty(mask.shape)
    compiled.returns_into(mask.sum(axis=1), float(gamma), bool(normalize), bool(discount_weights), EPS, out)
    return out


def batch_returns(mask: np.ndarray, choices: list["Choices"]) -> np.ndarray:
    """`episode_returns` of each learner under its own choices (gamma, standardisation,
    gamma^t), computed per group of learners that share them: each row depends on its own
    episode alone, so the grouping changes no bit."""
    kinds = [(c.gamma, c.normalize_returns, c.discount_weights) for c in choices]
    if len(set(kinds)) == 1:
        return episode_returns(mask, *kinds[0])
    out = np.zeros(mask.shape)
    for kind in dict.fromkeys(kinds):
        rows = np.flatnonzero([k == kind for k in kinds])
        out[rows] = episode_returns(mask[rows], *kind)
    return out


def loss_torch(rows: torch.Tensor, ep: Episodes, returns: np.ndarray) -> torch.Tensor:
    """Minus Eq. 23 summed over learners: -sum_n sum_t log pi(a_t|s_t) G_t. Each learner's
    gradient is that of its own term, since its parameters appear in no other term."""
    import torch

    logp = log_probs_torch(
        unpack(rows),
        torch.from_numpy(ep.obs),
        torch.from_numpy(ep.actions),
        None if ep.drop is None else torch.from_numpy(ep.drop),
    )
    return -(logp * torch.from_numpy(returns).to(rows.dtype)).sum()


# Each learner's gradient is taken on its episode padded to the shortest of these lengths
# that holds it. The padded length thus depends on the learner alone, so a learner meets
# the same array shapes trained solo or in any batch: that matters because torch's matmul
# backward sums over time in an order that depends on the padded length. (All are
# multiples of 8 steps, which keeps every learner's slice 64-byte aligned.)
PAD_LENGTHS = (32, 64, 128, MAX_STEPS)


def compute_gradient(backend: str, rows: np.ndarray, ep: Episodes, returns: np.ndarray) -> np.ndarray:
    """d(-Eq. 23)/d(rows), (N, ROW). The compiled backend reads each learner's real steps
    only; the torch and numpy backends take one group of learners per padded length
    (PAD_LENGTHS)."""
    rows = np.asarray(rows)
    if backend == "compiled":
        np_rows = np.ascontiguousarray(rows)
        same = ep.pre is not None and ep.pre.dtype == np_rows.dtype  # the rollout's forward pass, of these rows
        return compiled.gradient_of(np_rows, ep.obs, ep.actions, returns, ep.lengths, ep.drop,
                                    ep.pre if same else None, ep.gaps if same else None)
    bucket = np.searchsorted(PAD_LENGTHS, ep.lengths)  # the shortest padded length >= each episode
    buckets = np.unique(bucket)
    if len(buckets) == 1:  # one group: no gather/scatter
        t = PAD_LENGTHS[buckets[0]]
        return _gradient(backend, rows, ep.select(slice(None), t), np.ascontiguousarray(returns[:, :t]))
    grad = np.zeros_like(rows)
    for b in buckets:
        group, t = np.flatnonzero(bucket == b), PAD_LENGTHS[b]
        grad[group] = _gradient(backend, rows[group], ep.select(group, t), np.ascontiguousarray(returns[group, :t]))
    return grad


def _gradient(backend: str, rows: np.ndarray, ep: Episodes, returns: np.ndarray) -> np.ndarray:
    """By torch autograd, or by the hand-written backprop of Algorithm 1
    (cpreplicate.engine.backprop), which never sees torch."""
    if backend == "torch":
        import torch

        with torch.enable_grad():
            # a copy in torch's own (64-byte aligned) memory, where torch's kernels always had
            # the rows: a BLAS may split its work by the alignment of what it is given, and
            # the torch backend's bits stay what they were
            leaf = torch.from_numpy(rows).clone().requires_grad_(True)
            loss_torch(leaf, ep, returns).backward()
        return leaf.grad.numpy()
    from cpreplicate.engine import backprop

    if ep.drop is not None:
        raise BadInput(_NUMPY_NO_DROPOUT)
    # A diverging learner overflows (exp, matmul); that is found after the step, per learner
    with np.errstate(over="ignore", invalid="ignore"):
        grads = backprop.reinforce_gradient(unpack(rows), ep.obs, ep.actions, returns.astype(rows.dtype), ep.mask)
    return pack(grads)


def make_optimizer(name: str, param: torch.Tensor, lr: float) -> torch.optim.Optimizer:
    import torch

    if name == "adam":
        # fused: one element-wise kernel over the (N, 912) matrix; rows are multiples of 16
        # floats, so every learner's slice meets the same vector code whatever N is
        return torch.optim.Adam([param], lr=lr, fused=True)
    return torch.optim.SGD([param], lr=lr, fused=True)


# --------------------------------------------------------------------------------------
# 5. Training loop
# --------------------------------------------------------------------------------------
def gym_solved_at(steps: list[int] | np.ndarray, threshold: float = SOLVE_THRESHOLD) -> int | None:
    """Gym's old "episodes before solve": the first 0-based i with mean(steps[i:i+100]) >= 195."""
    arr = np.asarray(steps, dtype=np.float64)
    if arr.size < GYM_WINDOW:
        return None
    window = np.convolve(arr, np.ones(GYM_WINDOW), mode="valid") / GYM_WINDOW
    hits = np.flatnonzero(window >= threshold - 1e-9)
    return int(hits[0]) if hits.size else None


def ema_solved_at(steps: list[int] | np.ndarray, threshold: float = SOLVE_THRESHOLD) -> int | None:
    """1-based episode at which running = 0.05 R + 0.95 running (from 10) first exceeds 195."""
    running = 10.0
    for i, r in enumerate(steps, start=1):
        running = 0.05 * r + 0.95 * running
        if running > threshold:
            return i
    return None


def first_perfect(steps: list[int] | np.ndarray) -> int | None:
    """1-based episode of the first 200-step episode."""
    hits = np.flatnonzero(np.asarray(steps) >= MAX_STEPS)
    return int(hits[0]) + 1 if hits.size else None




@dataclass
class RuleState:
    """The stop rules (config.STOP_RULES) over one learner's episodes so far: their running
    statistics and, per rule, the 1-based episode after which it first held (its update
    done). One implementation serves training and `stop_episodes`."""

    running: float = 10.0  # ema: 0.05 R + 0.95 running, from 10
    running_2017: float = 10.0  # ema-2017: 0.99 running + 0.01 t, t = R - 1 (the last step's index)
    window: int = 0  # gym: the sum of the last GYM_WINDOW episode lengths (exact integers)
    perfect_run: int = 0  # perfect-100: 200-step episodes in a row, to the latest
    fired: dict[str, int] = field(default_factory=dict)

    def update(self, steps: list[int]) -> list[str]:
        """Account for the latest episode, `steps[-1]`; returns the rules that first fire now."""
        length, n = steps[-1], len(steps)
        self.running = 0.05 * length + 0.95 * self.running
        self.running_2017 = 0.99 * self.running_2017 + 0.01 * (length - 1)
        self.window += length - (steps[-1 - GYM_WINDOW] if n > GYM_WINDOW else 0)
        self.perfect_run = self.perfect_run + 1 if length >= MAX_STEPS else 0
        holds = {
            "gym": n >= GYM_WINDOW and self.window >= GYM_WINDOW * SOLVE_THRESHOLD,
            "ema": self.running > SOLVE_THRESHOLD,
            "ema-2017": self.running_2017 > SOLVE_THRESHOLD,
            "perfect-100": self.perfect_run >= PERFECT_RUN,
        }
        new = [r for r in STOP_RULES if holds[r] and r not in self.fired]
        for r in new:
            self.fired[r] = n
        return new

    def state(self) -> dict:
        return {"running": self.running, "running_2017": self.running_2017, "window": self.window,
                "perfect_run": self.perfect_run, "fired": dict(self.fired)}


def stop_episodes(steps: list[int] | np.ndarray) -> dict[str, int | None]:
    """Per stop rule, the 1-based episode of `steps` after which it first holds (None: never)."""
    rules, seen = RuleState(), []
    for length in np.asarray(steps).tolist():
        seen.append(int(length))
        rules.update(seen)
    return {r: rules.fired.get(r) for r in STOP_RULES}


@dataclass(frozen=True)
class Choices:
    """The train choices that may differ between the learners of one batch. The rest of
    TrainParams (dtype, dropout, backend, stop, max_episodes) is the batch's own."""

    gamma: float
    optimizer: str
    lr: float
    normalize_returns: bool
    discount_weights: bool

    @classmethod
    def of(cls, gamma: float, p: TrainParams) -> "Choices":
        return cls(float(gamma), p.optimizer, p.lr, p.normalize_returns, p.discount_weights)

    def plain(self) -> list:
        return [self.gamma, self.optimizer, self.lr, self.normalize_returns, self.discount_weights]


CHOICE_KEYS = ("optimizer", "lr", "normalize_returns", "discount_weights")  # TrainParams fields in Choices
Spec = tuple[int, Choices]  # one learner: its seed and its choices


def specs_of(gamma: float, seeds: list[int], params: TrainParams) -> list[Spec]:
    """The learners of `train(gamma, seeds, params, ...)`."""
    return [(int(s), Choices.of(gamma, params)) for s in seeds]


@dataclass
class Learner:
    """Book-keeping of one seed: its curve, its stop rules, whether it still learns."""

    seed: int
    streams: Streams
    choices: Choices
    steps: list[int] = field(default_factory=list)
    rules: RuleState = field(default_factory=RuleState)
    stopped: str | None = None  # a stop rule, "all", "max_episodes" or "diverged"

    @property
    def running(self) -> float:
        return self.rules.running

    def record(self, length: int, stop: str) -> list[str]:
        """Account for an episode of `length` steps; returns the rules that first fired."""
        self.steps.append(length)
        new = self.rules.update(self.steps)
        if stop in self.rules.fired:
            self.stopped = stop
        elif stop == "all" and len(self.rules.fired) == len(STOP_RULES):
            self.stopped = "all"
        return new


SOLVED_STOPS = (*STOP_RULES, "all")  # stops that mean a learner met its rule (for progress)
SNAPSHOT_STOPS = ("none", "all")  # stops under which every rule's firing saves the policy
# The compiled backend's blocks (Batch.advance): at most BLOCK_EPISODES episodes, and about
# BLOCK_LEARNER_EPISODES learner-episodes (0.1-0.2 s), between the checks for a signal.
BLOCK_EPISODES, BLOCK_LEARNER_EPISODES = 64, 4096


@dataclass
class Finished:
    """What the output files need of a learner that has stopped learning."""

    index: int  # its place in the run's learners (seeds repeat when runs train together)
    seed: int
    steps: np.ndarray  # int16: the length of every episode it played
    stopped: str
    running: float
    row: np.ndarray  # (ROW,) its final parameters
    fired: dict[str, int] = field(default_factory=dict)  # rule -> 1-based episode it first fired
    snapshots: dict[str, np.ndarray] = field(default_factory=dict)  # rule -> parameters then (stop none/all)
    # its policy files' bytes (policy_files), when a driver encoded them while other shards
    # trained; never checkpointed: write_outputs encodes whatever is not here
    files: dict[str, bytes] | None = None


@dataclass
class Progress:
    episode: int
    max_episodes: int
    active: int
    solved: int
    total: int
    recent_mean: float  # mean of the running reward 0.05 R + 0.95 running over the learners so far
    chunk: int = 0  # the batch of seeds under way (0-based), when a seed set is split (MEMORY_BUDGET)
    chunks: int = 1
    resumed: int | None = None  # the episode the seeds under way resumed from (None: they started afresh)


class Interrupted(StageInterrupted):
    """SIGINT/SIGTERM stopped training. `checkpoint` holds the run so far (None: no
    episode had been played and nothing was saved)."""

    def __init__(self, checkpoint: Path | None, episode: int, signum: int, chunk: int = 0, chunks: int = 1):
        where = f"at episode {episode}" + (f" of seed batch {chunk + 1}/{chunks}" if chunks > 1 else "")
        if checkpoint is None:
            msg = f"interrupted by signal {signum} before training started; nothing was saved"
        else:
            msg = f"interrupted {where}; checkpoint saved to {checkpoint}"
        super().__init__(msg, signum)
        self.checkpoint, self.episode, self.chunk = checkpoint, episode, chunk


# --------------------------------------------------------------------------------------
# Inputs, and how many learners train at once
# --------------------------------------------------------------------------------------
# A run's seeds are trained in batches ("chunks") of as many learners as fit MEMORY_BUDGET
# bytes of working memory. A learner's run depends on its seed and the settings alone
# (solo == batch), so the split changes no result, only the peak memory; the budget is a
# fixed constant so that a run never depends on the machine.
MEMORY_BUDGET = 1 << 30
_NUMPY_NO_DROPOUT = "backend 'numpy' supports dropout 0 only; use backend 'torch' for dropout > 0"


def bytes_per_learner(params: TrainParams) -> int:
    """An upper estimate of what one learner adds to the peak memory of a batch (measured
    peaks are about half of it): the update's activations and their gradients for a
    200-step episode, dropout's per-step uniforms, parameter copies and Adam's moments,
    the episode buffers, its curve and its Python objects."""
    item = np.dtype(params.dtype).itemsize
    activations = 8 * MAX_STEPS * HIDDEN * item  # hidden layer in autograd/backprop.py, forward and backward
    dropout = 3 * MAX_STEPS * HIDDEN * 8 if params.dropout > 0 else 0  # uniforms (float64), mask, scale
    rows = 8 * ROW * item  # param, grad, Adam moments, final and pre-step rows, compaction copies
    episode = MAX_STEPS * (4 * 4 + 4 * item + 8 + 8 * 8)  # obs, actions, thresholds, returns
    curve = 8 * params.max_episodes  # the list of episode lengths
    return activations + dropout + rows + episode + curve + 4096


def plan_chunks(n_seeds: int, params: TrainParams) -> list[int]:
    """Sizes of the successive batches that `n_seeds` learners train in."""
    size = max(1, MEMORY_BUDGET // bytes_per_learner(params))
    return [min(size, n_seeds - start) for start in range(0, n_seeds, size)]


# Shards: with W > 1 workers (processes, Ray tasks) a run's seeds split into contiguous
# shards pulled from a queue, so a worker that drew short-lived learners takes the next
# shard while another still trains learners that run to the budget. The compiled backend
# trains learner by learner in blocks of episodes (Batch.advance), so a small shard costs
# hardly more per learner than a large one: about SHARDS_PER_WORKER shards per worker, for
# balance, of at least MIN_SHARD learners unless that would leave a worker without one.
SHARDS_PER_WORKER = 4
MIN_SHARD = 5
# The cost model for a worker count left to the machine (workers: null): a split pays a
# worker's start and a result's hand-over (tens of ms), and is only worth it above about
# SPLIT_MIN learner-episodes of work (at most n_seeds x max_episodes; ~25 us each).
SPLIT_MIN = 20_000


def worth_splitting(n_seeds: int, params: TrainParams) -> bool:
    """Whether a run of `n_seeds` learners may gain from more than one worker at all."""
    return n_seeds > 1 and n_seeds * params.max_episodes > SPLIT_MIN


def plan_shards(n_seeds: int, params: TrainParams, workers: int, per_machine: int | None = None) -> list[int]:
    """Sizes of the shards `n_seeds` learners train in with `workers` workers at once, of
    which `per_machine` (default: all) share one machine's MEMORY_BUDGET; with one worker,
    the chunks of `plan_chunks`."""
    if workers <= 1:
        return plan_chunks(n_seeds, params)
    cap = max(1, MEMORY_BUDGET // (per_machine or workers) // bytes_per_learner(params))
    size = max(-(-n_seeds // (SHARDS_PER_WORKER * workers)), min(MIN_SHARD, -(-n_seeds // workers)))
    size = max(1, min(size, cap))
    return [min(size, n_seeds - start) for start in range(0, n_seeds, size)]


def check_inputs(gamma: float, seeds, params: TrainParams) -> list[int]:
    """Everything `train` can refuse without touching a file; returns the sorted seeds."""
    check_gamma(gamma)
    # summary.json records lr, and strict JSON has no inf or nan. (A finite lr may still
    # take a learner to non-finite parameters: that learner stops as "diverged".)
    if not (math.isfinite(params.lr) and params.lr > 0):
        raise BadInput(f"lr {params.lr} is not allowed; the learning rate must be a finite number > 0")
    if params.backend == "numpy" and params.dropout > 0:
        raise BadInput(_NUMPY_NO_DROPOUT)
    return check_seeds(seeds)


# --------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------
def checkpoint_path(out: Path) -> Path:
    """Next to, not inside, the output directory: `dvc repro` deletes a stage's outputs
    before running it, and the checkpoint must survive that to resume."""
    return out.parent / f".{out.name}.ckpt"


def shard_dir(out: Path) -> Path:
    """Beside the run's checkpoint: the checkpoints of the shards that worker processes or
    Ray tasks train (`shard-K.ckpt`, one per shard K of the run's plan). The name ends in
    .ckpt, so the same .dvcignore/.gitignore pattern hides it."""
    return out.parent / f".{out.name}.shards.ckpt"


def shard_path(sdir: Path, k: int) -> Path:
    return sdir / f"shard-{k}.ckpt"


def _config_key(gamma: float, seeds: list[int], p: TrainParams) -> dict:
    # where a run executes (executor, workers) and how often it saves never change a
    # result: a run resumed under another executor or worker count is the same run
    cfg = p.model_dump(exclude={"gammas", "seeds", "threads", "checkpoint_every", "executor", "workers"})
    return {"gamma": gamma, "seeds": list(seeds), **cfg}


# The file is this line, the SHA-256 (hex) of the payload and a newline, then the payload:
# torch.save's format of plain data (arrays as tensors, dicts, lists, numbers, strings,
# None), written and read by cpreplicate.dataio.torchfile without torch (and readable by
# torch.load(weights_only=True)); reading runs no code the file could name.
CHECKPOINT_MAGIC = b"cpreplicate checkpoint 2\n"
_CHECKPOINT_KEYS = {"config", "plan", "chunk", "finished", "batch"}
_SHARD_KEYS = {"config", "shard", "learners", "batch"}  # a shard checkpoint (shard_path)


def checkpoint_bytes(blob: dict) -> bytes:
    """The checkpoint file's bytes for `blob` (plain data and numpy arrays): header,
    checksum, torch.save-format payload."""
    payload = torchfile.dumps(blob)
    return CHECKPOINT_MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload


def write_checkpoint(path: Path, blob: dict) -> None:
    write_bytes_atomic(path, checkpoint_bytes(blob))


def _corrupt(path: Path, reason: str) -> BadInput:
    return BadInput(f"checkpoint {path} is corrupt ({reason}); rerun with --fresh to discard it and start over")


# The largest checkpoint read: far above any run's (a learner's state and curve are tens of
# KB), far below what would exhaust the memory of the machine reading it.
CHECKPOINT_LIMIT = 4 << 30


def read_checkpoint(path: Path, keys: set[str] = _CHECKPOINT_KEYS) -> dict:
    """The blob `write_checkpoint` saved; BadInput (one line, naming the file) if the file
    is not exactly that: a flipped bit or a cut-off file must not resume into another run.
    Only a regular file is read, never through a symlink, at most CHECKPOINT_LIMIT bytes
    (files.read_regular)."""
    try:
        data = read_regular(path, CHECKPOINT_LIMIT)
    except OSError as exc:
        raise _corrupt(path, f"unreadable: {exc.strerror}") from exc
    return parse_checkpoint(path, data, keys)


def read_shard_bytes(path: Path) -> bytes | None:
    """A shard checkpoint's bytes for a worker to parse, or None if there is none; read as
    read_checkpoint reads (a regular file, no symlink, bounded), BadInput otherwise."""
    if not os.path.lexists(path):
        return None
    try:
        return read_regular(path, CHECKPOINT_LIMIT)
    except OSError as exc:
        raise _corrupt(path, f"unreadable: {exc.strerror}") from exc


def parse_checkpoint(path: Path, data: bytes, keys: set[str] = _CHECKPOINT_KEYS) -> dict:
    """`read_checkpoint` of bytes already read (`path` names them in messages)."""
    corrupt = functools.partial(_corrupt, path)
    start = len(CHECKPOINT_MAGIC) + 65  # magic, 64 hex digits, newline
    if not data:
        raise corrupt("empty file")
    if not data.startswith(CHECKPOINT_MAGIC):
        raise corrupt("truncated header" if CHECKPOINT_MAGIC.startswith(data) else "not a cpreplicate checkpoint")
    if len(data) < start or data[start - 1 : start] != b"\n":
        raise corrupt("truncated header")
    payload = data[start:]
    if hashlib.sha256(payload).hexdigest().encode() != data[len(CHECKPOINT_MAGIC) : start - 1]:
        raise corrupt("checksum mismatch: truncated or altered")
    try:
        F.check_torch_zip(payload, "payload")  # nothing in it unpacks to more than the file holds
        blob = torchfile.loads(payload)  # plain data and arrays only: no code, no torch
        F.check_checkpoint(blob, keys)  # a valid SHA over the wrong structure, bombs
    except BadInput as exc:
        raise corrupt(str(exc)) from exc
    except Exception as exc:  # whatever the restricted unpickler refuses, in one line
        raise corrupt(f"not plain data: {type(exc).__name__}: {' '.join(str(exc).split())[:120]}") from exc
    return blob


def resumable_checkpoint(ckpt: Path, key: dict, resume: bool, fresh: bool, n_learners: int) -> dict | None:
    """The checkpoint to resume from, or None to start over. A checkpoint is an
    interrupted run's only copy, so one that cannot be resumed stops the run (BadInput)
    rather than being overwritten, unless `fresh` says to discard it."""
    if fresh or not (ckpt.exists() or ckpt.is_symlink()):
        return None
    if not resume:
        raise BadInput(
            f"resuming was declined but a checkpoint exists at {ckpt}; resume it (drop --no-resume), "
            "or delete it / pass --fresh to start over"
        )
    saved = read_checkpoint(ckpt)
    if saved["config"] != key:
        raise BadInput(
            f"a checkpoint of another configuration exists at {ckpt}; resume with the same settings, "
            "or delete it / pass --fresh to start over"
        )
    if sum(saved["plan"]) != n_learners or not 0 <= saved["chunk"] <= len(saved["plan"]):
        raise _corrupt(ckpt, "its seed batches do not match its seeds")
    return saved


def remove_checkpoint_leftovers(ckpt: Path, sdir: Path) -> None:
    """A killed run's temporaries of its checkpoint writes (`..NAME.ckpt.XXXXXXXX.tmp`,
    `.shard-K.ckpt.XXXXXXXX.tmp` in the shard directory); only those names, only in a real
    shard directory (BadInput for a symlink there). Called holding the output's lock."""
    check_own_dir(sdir, "the shard checkpoint directory")
    remove_leftovers(ckpt.parent, re.escape(ckpt.name))
    remove_leftovers(sdir, r"shard-[0-9]+\.ckpt")


def check_shard_dir(sdir: Path, ckpt: Path, saved: dict | None, fresh: bool) -> None:
    """Shard checkpoints belong to the run checkpoint beside them: without it they are
    another run's leftovers, which are neither resumed nor deleted unasked."""
    check_own_dir(sdir, "the shard checkpoint directory")
    if saved is None and not fresh and (sdir.exists() or sdir.is_symlink()):
        raise BadInput(
            f"shard checkpoints of an interrupted run exist at {sdir} without its checkpoint {ckpt}; "
            "delete them or pass --fresh to start over"
        )


def shard_states(sdir: Path, key: dict, plan: list[int], learners: list[list]) -> dict[int, dict]:
    """The saved batch state of every shard that has a checkpoint in `sdir`, by shard index;
    BadInput (corrupt) for a file that is not exactly one of this run's shards."""
    check_own_dir(sdir, "the shard checkpoint directory")
    if not sdir.is_dir():
        return {}
    bounds = np.cumsum([0, *plan]).tolist()
    states = {}
    for path in sorted(sdir.glob("shard-*.ckpt")):
        blob = read_checkpoint(path, _SHARD_KEYS)
        k = blob["shard"]
        if blob["config"] != key or not isinstance(k, int) or not 0 <= k < len(plan) or path != shard_path(sdir, k) \
                or blob["learners"] != learners[bounds[k] : bounds[k + 1]]:
            raise _corrupt(path, "it is not a shard of the run checkpoint beside it")
        states[k] = blob["batch"]
    return states


def newest_state(*states: dict | None) -> dict | None:
    """Of saved states of one shard (the same deterministic run at different episodes),
    the one furthest along."""
    found = [s for s in states if s is not None]
    return max(found, key=lambda s: s["episode"]) if found else None


def run_shard(specs: list[Spec], params: TrainParams, state: dict | None, save, report, should_stop, offset: int = 0):
    """Train one shard (a Batch) to its end, as a worker does. `state`: where to resume (None:
    from scratch); `save(state)` stores a checkpoint (every checkpoint_every episodes);
    `report(batch)` after each episode; `should_stop()` polled before each episode: then
    the shard is saved and None returned. Returns `_pack_finished` of its learners, whose
    indices in the run start at `offset`."""
    batch = Batch.restore(state, specs, params) if state is not None else Batch.start(specs, params)
    unsaved = False
    while batch.learning(params):
        if should_stop():
            if unsaved:
                save(batch.state())
            return None
        batch.advance(params)
        unsaved = True
        if batch.episode % params.checkpoint_every == 0 and batch.active:
            save(batch.state())
            unsaved = False
        report(batch)
    return _pack_finished(batch.finished(offset), np.dtype(params.dtype))


def set_threads(params: TrainParams) -> None:
    """torch's intra-op threads, for the backends that compute with torch; the compiled
    backend's kernels are single-threaded, and loading torch only to set them would cost
    its ~2 s import."""
    if params.backend != "compiled":
        import torch

        torch.set_num_threads(params.threads)


def _pack_rows(rows: list[np.ndarray], dtype: np.dtype) -> np.ndarray:
    return np.stack(rows) if rows else np.zeros((0, ROW), dtype=dtype)


def _pack_snapshots(owners: list[int], snapshots: list[dict[str, np.ndarray]], dtype: np.dtype) -> dict:
    """Rule snapshots of many learners as plain data: owner, rule and row per snapshot."""
    flat = [(o, r, row) for o, snap in zip(owners, snapshots) for r, row in snap.items()]
    return {"owner": [o for o, _, _ in flat], "rule": [r for _, r, _ in flat],
            "rows": _pack_rows([row for _, _, row in flat], dtype)}


def _unpack_snapshots(packed: dict) -> dict[int, dict[str, np.ndarray]]:
    out: dict[int, dict[str, np.ndarray]] = {}
    for o, r, row in zip(packed["owner"], packed["rule"], packed["rows"]):
        out.setdefault(o, {})[r] = row
    return out


def _pack_curves(curves: list) -> dict:
    """Episode lengths of many learners as two arrays (compact, and plain data)."""
    lengths = np.array([len(c) for c in curves], dtype=np.int64)
    flat = np.concatenate([np.asarray(c, dtype=np.int16) for c in curves]) if curves else np.zeros(0, np.int16)
    return {"lengths": lengths, "steps": flat}


def _unpack_curves(packed: dict) -> list[np.ndarray]:
    return np.split(packed["steps"], np.cumsum(packed["lengths"])[:-1]) if len(packed["lengths"]) else []


def _pack_finished(finished: list[Finished], dtype: np.dtype) -> dict:
    return {
        "index": [f.index for f in finished],
        "seeds": [f.seed for f in finished],
        "stopped": [f.stopped for f in finished],
        "running": [f.running for f in finished],
        "fired": [dict(f.fired) for f in finished],
        "rows": _pack_rows([f.row for f in finished], dtype),
        "snapshots": _pack_snapshots([f.index for f in finished], [f.snapshots for f in finished], dtype),
        **_pack_curves([f.steps for f in finished]),
    }


def _unpack_finished(packed: dict) -> list[Finished]:
    curves, snaps = _unpack_curves(packed), _unpack_snapshots(packed["snapshots"])
    return [
        Finished(i, seed, steps, stopped, running, row, fired, snaps.get(i, {}))
        for i, seed, steps, stopped, running, row, fired in zip(
            packed["index"], packed["seeds"], curves, packed["stopped"], packed["running"], packed["rows"], packed["fired"])
    ]


# --------------------------------------------------------------------------------------
# One batch of learners
# --------------------------------------------------------------------------------------
class TorchOptimizer:
    """torch.optim's Adam or SGD (`make_optimizer`) over a parameter matrix that lives in
    torch's memory (64-byte aligned, as torch's kernels always had it) and is seen by the
    batch as the numpy view `param`; the torch and numpy backends' optimizer."""

    def __init__(self, name: str, lr: float, tensor: torch.Tensor):
        self.name, self.lr, self.tensor = name, float(lr), tensor
        self.param = tensor.numpy()  # the same memory: the batch reads and writes it as numpy
        self.opt = make_optimizer(name, tensor, lr)

    @classmethod
    def start(cls, name: str, lr: float, rows: np.ndarray) -> "TorchOptimizer":
        import torch

        return cls(name, lr, torch.from_numpy(np.ascontiguousarray(rows)).clone())

    def step(self, grad: np.ndarray) -> None:
        import torch

        self.tensor.grad = torch.from_numpy(np.ascontiguousarray(grad)).clone()  # in torch's memory too
        self.opt.step()

    def state(self) -> dict:
        """torch.optim's state_dict with its tensors as numpy arrays (plain data for a checkpoint)."""
        import torch

        sd = self.opt.state_dict()
        return {"state": {i: {k: v.numpy().copy() if torch.is_tensor(v) else v for k, v in st.items()}
                          for i, st in sd["state"].items()},
                "param_groups": sd["param_groups"]}

    @classmethod
    def restore(cls, name: str, lr: float, param: np.ndarray, state: dict) -> "TorchOptimizer":
        import torch

        new = cls.start(name, lr, param)
        tensors = {i: {k: torch.from_numpy(np.asarray(v)).clone() if isinstance(v, np.ndarray) else v
                       for k, v in st.items()} for i, st in state["state"].items()}
        new.opt.load_state_dict({"state": tensors, "param_groups": state["param_groups"]})
        return new

    def select(self, keep: list[int]) -> "TorchOptimizer":
        """The optimizer of rows `keep` only, its state (moments, step) carried over."""
        import torch

        new = TorchOptimizer(self.name, self.lr, self.tensor.detach()[keep].clone())
        old_state = self.opt.state.get(self.tensor, {})
        if old_state:
            new.opt.state[new.tensor] = {
                k: (v[keep].clone() if torch.is_tensor(v) and v.ndim > 0 else v.clone() if torch.is_tensor(v) else v)
                for k, v in old_state.items()
            }
        return new


@dataclass
class Group:
    """The active learners of a batch that share an optimizer and step size: their rows of
    one parameter matrix (in `active` order) and one optimizer over it."""

    optimizer: str
    lr: float
    param: np.ndarray  # (rows, ROW); a TorchOptimizer's own memory, for the torch and numpy backends
    opt: compiled.Optimizer | TorchOptimizer  # the compiled backend's own, else torch's
    active: list[int]  # learner indices, row by row

    @classmethod
    def start(cls, optimizer: str, lr: float, rows: np.ndarray, active: list[int], backend: str) -> "Group":
        if backend == "compiled":
            param = np.array(rows, order="C")
            return cls(optimizer, lr, param, compiled.Optimizer(optimizer, lr, param.shape, param.dtype), active)
        opt = TorchOptimizer.start(optimizer, lr, rows)
        return cls(optimizer, lr, opt.param, opt, active)

    def step(self, grad: np.ndarray) -> None:
        """One update of every row by its gradient."""
        if isinstance(self.opt, compiled.Optimizer):
            self.opt.step(self.param, grad)
        else:
            self.opt.step(grad)

    def state(self) -> dict:
        return {"optimizer": self.optimizer, "lr": self.lr, "active": list(self.active),
                "param": self.param.copy(), "state": self.opt.state()}

    @classmethod
    def restore(cls, st: dict, backend: str) -> "Group":
        name, lr, active = st["optimizer"], st["lr"], list(st["active"])
        if backend == "compiled":
            return cls(name, lr, np.array(st["param"], order="C"), compiled.Optimizer.restore(name, lr, st["state"]), active)
        opt = TorchOptimizer.restore(name, lr, st["param"], st["state"])
        return cls(name, lr, opt.param, opt, active)

    def compact(self, keep: list[int]) -> None:
        """Keep rows `keep` only (stopped learners leave the matrix and the optimizer state)."""
        if isinstance(self.opt, compiled.Optimizer):
            self.param, self.opt = self.param[keep], self.opt.select(keep)  # fancy indexing: a C-contiguous copy
        else:
            self.opt = self.opt.select(keep)
            self.param = self.opt.param
        self.active = [self.active[j] for j in keep]


class Batch:
    """The learners of one shard. Learners that differ in their Choices train together:
    one rollout and one gradient for all, then each Group's optimizer steps its rows (a
    learner's result never depends on its batch-mates: see the module docstring). A
    learner that stops leaves its group, its final parameters kept in `final_rows`."""

    def __init__(self, learners: list[Learner], final_rows: np.ndarray, groups: list[Group], episode: int,
                 snapshots: dict[int, dict[str, np.ndarray]] | None = None):
        self.learners, self.final_rows, self.groups, self.episode = learners, final_rows, groups, episode
        self.snapshots = snapshots if snapshots is not None else {}  # learner -> rule -> parameters when it fired

    @property
    def active(self) -> list[int]:
        return [i for g in self.groups for i in g.active]

    @classmethod
    def start(cls, specs: list[Spec], params: TrainParams) -> "Batch":
        learners = [Learner(s, Streams.for_seed(s), c) for s, c in specs]
        rows = np.stack([initial_row(l.streams.init_seed) for l in learners]).astype(params.dtype)
        members: dict[tuple[str, float], list[int]] = {}
        for i, l in enumerate(learners):
            members.setdefault((l.choices.optimizer, l.choices.lr), []).append(i)
        groups = [Group.start(opt, lr, rows[idx], idx, params.backend) for (opt, lr), idx in members.items()]
        return cls(learners, rows, groups, 0)

    @classmethod
    def restore(cls, state: dict, specs: list[Spec], params: TrainParams) -> "Batch":
        learners = [Learner(s, Streams.for_seed(s), c) for s, c in specs]
        for l, st, steps in zip(learners, state["learners"], _unpack_curves(state["curves"])):
            l.steps, l.stopped = steps.tolist(), st["stopped"]
            l.rules = RuleState(**st["rules"])
            l.streams.restore(st["streams"])
        groups = [Group.restore(g, params.backend) for g in state["groups"]]
        return cls(learners, np.array(state["final_rows"]), groups, state["episode"], _unpack_snapshots(state["snapshots"]))

    def state(self) -> dict:
        owners = sorted(self.snapshots)
        return {
            "episode": self.episode,
            "final_rows": self.final_rows,
            "groups": [g.state() for g in self.groups],
            "learners": [{"rules": l.rules.state(), "stopped": l.stopped, "streams": l.streams.state()} for l in self.learners],
            "curves": _pack_curves([l.steps for l in self.learners]),
            "snapshots": _pack_snapshots(owners, [self.snapshots[o] for o in owners], self.final_rows.dtype),
        }

    def learning(self, params: TrainParams) -> bool:
        return bool(self.active) and self.episode < params.max_episodes

    def play_and_learn(self, params: TrainParams) -> None:
        """Algorithm 2's loop body for every active learner: play one episode, update once."""
        active = self.active
        batch = [self.learners[i] for i in active]
        rows = self.groups[0].param if len(self.groups) == 1 else np.concatenate([g.param for g in self.groups])
        ep = rollout(rows, [l.streams for l in batch], params.dropout, np.dtype(params.dtype))
        returns = batch_returns(ep.mask, [l.choices for l in batch])
        before = rows.copy()  # the last finite parameters, should this step diverge
        grad = compute_gradient(params.backend, rows, ep, returns)
        start = 0
        for g in self.groups:
            g.step(grad[start : start + len(g.active)])
            start += len(g.active)
        self.episode += 1
        after = self.groups[0].param if len(self.groups) == 1 else np.concatenate([g.param for g in self.groups])
        # A learner whose update left a non-finite parameter has diverged: it can learn no
        # more, and it keeps the parameters it played its last episode with. The test is
        # per row, so the other learners go on exactly as they would have alone.
        diverged = (~np.isfinite(after).all(axis=1)).tolist()
        snapshot = params.stop in SNAPSHOT_STOPS
        for j, (i, l, length, bad) in enumerate(zip(active, batch, ep.lengths.tolist(), diverged)):
            fired = l.record(int(length), params.stop)
            if bad:
                l.stopped = "diverged"
            elif l.stopped is None and self.episode >= params.max_episodes:
                l.stopped = "max_episodes"
            if snapshot and fired:
                row = (before if bad else after)[j].copy()
                self.snapshots.setdefault(i, {}).update({r: row for r in fired})
            if l.stopped is not None:
                self.final_rows[i] = (before if bad else after)[j]
        self._compact()

    def _compact(self) -> None:
        """Stopped learners leave their groups, and empty groups the batch."""
        for g in self.groups:
            keep = [j for j, i in enumerate(g.active) if self.learners[i].stopped is None]
            if len(keep) < len(g.active):
                g.compact(keep)
        self.groups = [g for g in self.groups if g.active]

    def advance(self, params: TrainParams) -> None:
        """Algorithm 2's loop body for the active learners: one episode and update each, or,
        with the compiled backend (dropout 0), a block of them in one compiled call
        (`learn_block`), up to the next checkpoint and the episode budget. The block gives
        the bits of episode-by-episode steps; it only leaves Python less often."""
        if params.backend != "compiled" or params.dropout > 0:
            self.play_and_learn(params)
            return
        to_checkpoint = params.checkpoint_every - self.episode % params.checkpoint_every
        block = min(BLOCK_EPISODES, max(1, BLOCK_LEARNER_EPISODES // len(self.active)), to_checkpoint,
                    params.max_episodes - self.episode)
        self.learn_block(params, block)

    def learn_block(self, params: TrainParams, block: int) -> None:
        """`block` episodes (fewer for a learner that stops) of every active learner by
        compiled.learn_block; then the book-keeping `play_and_learn` does per episode."""
        active = self.active
        batch = [self.learners[i] for i in active]
        n, dt = len(active), np.dtype(params.dtype)
        rows = np.ascontiguousarray(np.concatenate([g.param for g in self.groups]))
        exp_avg = np.ascontiguousarray(np.concatenate([g.opt.exp_avg for g in self.groups]))
        exp_avg_sq = np.ascontiguousarray(np.concatenate([g.opt.exp_avg_sq for g in self.groups]))
        group = np.repeat(np.arange(len(self.groups)), [len(g.active) for g in self.groups])
        kind = np.array([0 if g.optimizer == "adam" else 1 for g in self.groups], dtype=np.int64)
        scalars = np.stack([g.opt.scalars(block, dt) for g in self.groups])
        # the streams' draws for the block, as `rollout` draws them episode by episode
        states = [(l.streams.env.bit_generator.state, l.streams.actions.bit_generator.state) for l in batch]
        state0 = np.stack([l.streams.env.uniform(low=-0.05, high=0.05, size=(block, 4)) for l in batch])
        uniforms = np.stack([l.streams.actions.random((block, MAX_STEPS)) for l in batch])
        ring = np.zeros((n, GYM_WINDOW), dtype=np.int64)
        for j, l in enumerate(batch):  # episode e's length at e % GYM_WINDOW
            last = l.steps[-GYM_WINDOW:]
            ring[j, np.arange(len(l.steps) - len(last), len(l.steps)) % GYM_WINDOW] = last
        count = np.array([len(l.steps) for l in batch], dtype=np.int64)
        running = np.array([[l.rules.running, l.rules.running_2017] for l in batch], dtype=np.float64)
        counters = np.array([[l.rules.window, l.rules.perfect_run] for l in batch], dtype=np.int64)
        fired = np.array([[l.rules.fired.get(r, 0) for r in STOP_RULES] for l in batch], dtype=np.int64)
        stop = STOP_RULES.index(params.stop) if params.stop in STOP_RULES else {"all": compiled.STOP_ALL, "none": compiled.STOP_NONE}[params.stop]
        lengths, played = np.zeros((n, block), dtype=np.int64), np.zeros(n, dtype=np.int64)
        stopped, final = np.zeros(n, dtype=np.int64), np.zeros_like(rows)
        snapshot = params.stop in SNAPSHOT_STOPS
        snaps = np.zeros((n if snapshot else 0, compiled.N_RULES, rows.shape[1]), dtype=rows.dtype)
        snapped = np.zeros((n, compiled.N_RULES), dtype=np.bool_)
        compiled.learn_block(
            rows, exp_avg, exp_avg_sq, group, kind, scalars,
            np.array([l.choices.gamma for l in batch], dtype=np.float64),
            np.array([l.choices.normalize_returns for l in batch], dtype=np.bool_),
            np.array([l.choices.discount_weights for l in batch], dtype=np.bool_), EPS,
            state0, uniforms, ring, count, running, counters, fired, stop, params.max_episodes,
            lengths, played, stopped, final, snaps, snapped)  # fmt: skip
        self.episode += int(played.max())
        names = {compiled.STOP_ALL: "all", compiled.STOPPED_MAX: "max_episodes", compiled.STOPPED_DIVERGED: "diverged"}
        for j, (i, l) in enumerate(zip(active, batch)):
            k = int(played[j])
            old = dict(l.rules.fired)
            l.steps.extend(lengths[j, :k].tolist())
            l.rules.running, l.rules.running_2017 = float(running[j, 0]), float(running[j, 1])
            l.rules.window, l.rules.perfect_run = int(counters[j, 0]), int(counters[j, 1])
            new = sorted((int(fired[j, r]), r) for r in range(compiled.N_RULES) if fired[j, r] and STOP_RULES[r] not in old)
            for episode, r in new:  # in the order they fired, as RuleState.update adds them
                l.rules.fired[STOP_RULES[r]] = episode
                if snapped[j, r]:
                    self.snapshots.setdefault(i, {})[STOP_RULES[r]] = snaps[j, r].copy()
            code = int(stopped[j])
            if code != compiled.ACTIVE:
                l.stopped = STOP_RULES[code] if code < compiled.N_RULES else names[code]
                self.final_rows[i] = final[j]
                if k < block:  # it drew episodes it never played: its streams as after episode k
                    l.streams.env.bit_generator.state, l.streams.actions.bit_generator.state = states[j]
                    l.streams.env.uniform(low=-0.05, high=0.05, size=(k, 4))
                    l.streams.actions.random((k, MAX_STEPS))
        start = 0
        for g in self.groups:
            end = start + len(g.active)
            g.param[:] = rows[start:end]
            g.opt.exp_avg[:], g.opt.exp_avg_sq[:] = exp_avg[start:end], exp_avg_sq[start:end]
            if g.optimizer == "adam":
                g.opt.step_count += block
            start = end
        self._compact()

    def finished(self, offset: int = 0) -> list[Finished]:
        """Every learner, as Finished; `offset`: the index of this batch's first learner in its run."""
        return [
            Finished(offset + i, l.seed, np.asarray(l.steps, dtype=np.int16), l.stopped, l.running, self.final_rows[i],
                     dict(l.rules.fired), self.snapshots.get(i, {}))
            for i, l in enumerate(self.learners)
        ]


def warm_kernels(params: TrainParams) -> None:
    """Load (compile, on a cold cache) the compiled backend's kernels for `params`' dtype
    in this process: forked workers then inherit them, where each would load or compile
    its own."""
    if params.backend != "compiled" or params.dropout > 0:
        return
    one = params.model_copy(update={"max_episodes": 1, "stop": "none"})
    Batch.start([(0, Choices.of(1.0, one))], one).learn_block(one, 1)


def keep_freed_memory() -> None:
    """Ask glibc to serve the update's ~10 MB temporaries from the heap and keep them when
    freed. By default each is a fresh mmap, and first-touch page faults then cost as much
    as the arithmetic (the CPU tuning guide of PyTorch recommends a caching allocator for
    the same reason). Results do not change; elsewhere than glibc this does nothing."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 32 * 1024 * 1024)  # M_MMAP_THRESHOLD: its maximum on 64-bit
        libc.mallopt(-1, 256 * 1024 * 1024)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        pass


def versions() -> dict[str, str]:
    from importlib.metadata import version

    out = {"python": platform.python_version()}
    for pkg in ("cpreplicate", "torch", "numpy", "gymnasium"):
        try:
            out[pkg] = version(pkg)
        except Exception:  # pragma: no cover - a source tree without metadata
            out[pkg] = "unknown"
    return out


# --------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------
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
        finished = _execute(specs, params, _config_key(gamma, seeds, params), checkpoint_path(out), shard_dir(out),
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
        keys.append(_config_key(r.gamma, seeds, r.params))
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
    states = shard_states(sdir, key, plan, plain) if saved is not None else {}

    from cpreplicate.engine import executors

    with contextlib.ExitStack() as stack:
        flag = interrupt if interrupt is not None else stack.enter_context(InterruptFlag())
        if flag.signum is not None:  # a signal came before any work: nothing to save or discard
            raise Interrupted(ckpt if saved is not None else None, 0, flag.signum)
        # where the shards run (BadInput for an unusable executor: before anything is written)
        executor = stack.enter_context(executors.open_executor(params, flag))
        if fresh:
            ckpt.unlink(missing_ok=True)
            executors.remove_shards(sdir)
        set_threads(params)
        keep_freed_memory()
        if plan is None:
            workers = executor.workers if params.workers is not None or worth_splitting(len(specs), params) else 1
            plan = plan_shards(len(specs), params, workers, executor.per_machine)
        finished = _unpack_finished(saved["finished"]) if saved is not None else []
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


def write_run(gamma: float, finished: list[Finished], params: TrainParams, out: Path, started: float) -> dict:
    """A run's whole output directory, written into a staging directory renamed into place."""
    with staged_dir(out) as staging:
        summary = write_outputs(gamma, finished, params, staging)
        timing = {"wall_seconds": time.perf_counter() - started, "threads": params.threads}
        F.write(staging / F.TIMING_NAME, F.validate(F.Timing, timing, out / F.TIMING_NAME))
    return summary


def _discard_checkpoints(ckpt: Path, sdir: Path) -> None:
    """The outputs are in place: only now are the checkpoints of no use (shards first: a
    run checkpoint without shards is still a whole run's state)."""
    from cpreplicate.engine import executors

    executors.remove_shards(sdir)
    ckpt.unlink(missing_ok=True)


@dataclass
class RunJob:
    """What every shard of a run shares, and the run's checkpoint paths."""

    specs: list[Spec]
    plain: list[list]  # specs as plain data (seed and Choices.plain()), as checkpoints hold them
    params: TrainParams
    key: dict
    plan: list[int]
    ckpt: Path
    sdir: Path

    def bounds(self) -> list[int]:
        return np.cumsum([0, *self.plan]).tolist()

    def shard_specs(self, k: int) -> list[Spec]:
        b = self.bounds()
        return self.specs[b[k] : b[k + 1]]

    def todo(self, finished: list[Finished]) -> list[int]:
        """The shards not all of whose learners are finished, in order."""
        done, b = {f.index for f in finished}, self.bounds()
        return [k for k in range(len(self.plan)) if not set(range(b[k], b[k + 1])) <= done]

    def save(self, finished: list[Finished], chunk: int, batch: "Batch | None" = None) -> None:
        blob = {"config": self.key, "plan": self.plan, "chunk": chunk,
                "finished": _pack_finished(finished, np.dtype(self.params.dtype)),
                "batch": None if batch is None else batch.state()}
        write_checkpoint(self.ckpt, blob)

    def shard_blob(self, k: int, state: dict) -> dict:
        b = self.bounds()
        return {"config": self.key, "shard": k, "learners": self.plain[b[k] : b[k + 1]], "batch": state}


def _train_here(job: RunJob, saved: dict | None, states: dict, finished: list[Finished], flag, progress) -> list[Finished]:
    """Every shard in this process, one after another (one worker, or one shard left)."""
    params, plan = job.params, job.plan
    batch, chunk = None, 0
    unsaved = False  # episodes played since the checkpoint on disk

    def report() -> None:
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


def encode_policy(path: Path, row: np.ndarray) -> bytes:
    """policy.pt's bytes for `row` (torch.save's format, by cpreplicate.dataio.torchfile). They pass
    the checks load_policy reads them through (float32 tensors of exactly their storage's
    size, as torchfile writes every array; finite values); `path` names the file in errors."""
    sd = state_dict_of(row)
    if not all(bool(np.isfinite(v).all()) for v in sd.values()):
        raise ValueError(f"{path}: a policy to write holds non-finite parameters")  # a bug, never a result
    return torchfile.dumps(sd)


def write_policy(path: Path, row: np.ndarray, sync: bool = True) -> None:
    """policy.pt of `row` (encode_policy); `sync=False` inside a staged directory
    (files.write_bytes_atomic)."""
    write_bytes_atomic(path, encode_policy(path, row), sync=sync)


def policy_files(f: Finished) -> dict[str, bytes]:
    """A finished learner's policy files, by path inside the run's directory: policy.pt,
    and policy-<rule>.pt per fired rule with stop none or all. A sharded run's driver
    encodes them as each shard finishes, while the others still train (executors)."""
    rows = {F.POLICY_NAME: f.row, **{F.snapshot_name(rule): row for rule, row in sorted(f.snapshots.items())}}
    return {f"seed-{f.seed}/{name}": encode_policy(Path(f"seed-{f.seed}") / name, row) for name, row in rows.items()}


def write_curves(path: Path, finished: list[Finished]) -> None:
    """curves.csv streamed learner by learner (csv.writer, as write_csv_atomic writes it):
    up to MAX_SEEDS x max_episodes rows need not be one string in memory. The file is
    inside a staging directory, which is what makes it appear whole or not at all, and
    durable (files.sync_tree) before it appears."""
    with open(path, "w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["seed", "episode", "steps"])
        for f in finished:
            writer.writerows(zip(itertools.repeat(f.seed), range(1, len(f.steps) + 1), f.steps.tolist()))


def write_outputs(gamma: float, finished: list[Finished], params: TrainParams, out: Path) -> dict:
    """policy.pt per seed (policy-<rule>.pt per fired rule with stop none or all),
    curves.csv, summary.json — everything bit-reproducible. `out` is a staged directory
    (write_run), made durable as a whole: no fsync per file."""
    summary = {
        "gamma": gamma,
        "params": params.model_dump(exclude={"gammas", "seeds", *F.EXECUTION_KEYS}),  # not executor, workers: never a result
        "versions": versions(),
        "threads": params.threads,
        "seeds": {str(f.seed): _seed_summary(f) for f in finished},
    }
    checked = F.validate(F.TrainSummary, summary, out / F.SUMMARY_NAME)  # the schema readers hold it to
    for f in finished:
        for name, data in (f.files if f.files is not None else policy_files(f)).items():
            write_bytes_atomic(out / name, data, sync=False)
    write_curves(out / F.CURVES_NAME, finished)
    F.write(out / F.SUMMARY_NAME, checked)
    return summary


def _seed_summary(f: Finished) -> dict:
    steps = f.steps.tolist()
    return {
        "episodes": len(steps),
        "solved_gym": gym_solved_at(steps),
        "solved_ema": ema_solved_at(steps),
        "first_perfect": first_perfect(steps),
        "env_steps": int(sum(steps)),
        "stopped": f.stopped,
        "stops": {r: f.fired.get(r) for r in STOP_RULES},
    }
