"""The batched policy: every learner's 4-128-2 network lives in one row of a flat parameter
matrix, so one compiled call (or one numpy/torch call) serves all learners.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from cpreplicate.engine import compiled
from cpreplicate.engine.backprop import PARAM_SHAPES

if TYPE_CHECKING:  # the torch and numpy backends import torch when they run, never this module
    import torch
    from torch import nn


HIDDEN = 128


# The flat per-learner parameter vector: [W1 (128*4) | b1 (128) | W2 (2*128) | b2 (2) | pad].
# The pad (zeros, zero gradient, so Adam never moves it) makes each learner's row a
# multiple of 16 floats: vectorised kernels then treat every learner's slice alike.
_LAYOUT = tuple(PARAM_SHAPES.items())  # state_dict keys and shapes, in Sequential order


_N_PARAMS = sum(math.prod(s) for _, s in _LAYOUT)  # 898
ROW = -(-_N_PARAMS // 16) * 16  # 912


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
