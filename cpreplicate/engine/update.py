"""One episode for every active learner (`rollout`, the compiled `_play`), then Algorithm 2's
update: Eq. 3 returns, the gradient of Eq. 23 (compiled, torch or numpy backprop), and
the torch optimizers of the torch and numpy backends.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from cpreplicate.engine import compiled
from cpreplicate.engine.rows import HIDDEN, log_probs_torch, pack, unpack
from cpreplicate.engine.streams import Streams
from cpreplicate.errors import BadInput
from cpreplicate.task.cartpole import MAX_STEPS

if TYPE_CHECKING:  # the torch and numpy backends import torch when they run, never this module
    import torch


EPS = float(np.finfo(np.float32).eps)  # the PyTorch example's eps in (G - mean) / (std + eps)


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


NUMPY_NO_DROPOUT = "backend 'numpy' supports dropout 0 only; use backend 'torch' for dropout > 0"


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
        assert leaf.grad is not None  # backward() filled it
        return leaf.grad.numpy()
    from cpreplicate.engine import backprop

    if ep.drop is not None:
        raise BadInput(NUMPY_NO_DROPOUT)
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
