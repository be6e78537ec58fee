"""The 4-128-2 ReLU/softmax policy outside training: its file (policy.pt, read safely), its
forward pass in numpy, and an actor (obs -> action) for gymnasium. Its parameters are the
state_dict arrays of policy.pt ("0.weight" (128, 4), "0.bias", "2.weight" (2, 128),
"2.bias"; backprop.PARAM_SHAPES)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from cpreplicate.dataio import formats as F
from cpreplicate.engine.backprop import PARAM_SHAPES
from cpreplicate.errors import BadInput

MODES = F.EVAL_MODES
POLICY_DTYPES = (torch.float32, torch.float64)


def logit_gap(params: dict, obs: np.ndarray, dropout_scale: np.ndarray | None = None) -> np.ndarray:
    """logit(action 1) - logit(action 0) for every learner: obs (N, 4) -> (N,).
    With two actions softmax is the logistic of this gap: P(a=1) = 1 / (1 + exp(-gap))."""
    h = np.matmul(params["0.weight"], obs[:, :, None])[:, :, 0]
    h += params["0.bias"]
    np.maximum(h, 0, out=h)
    if dropout_scale is not None:
        h *= dropout_scale
    logits = np.matmul(params["2.weight"], h[:, :, None])[:, :, 0] + params["2.bias"]
    return logits[:, 1] - logits[:, 0]


def load_policy(path: Path) -> dict[str, np.ndarray]:
    """Read a policy.pt (plain state_dict of the 4-128-2 Sequential) as float64 arrays.
    Anything else is one clear error naming the path (and the key): never a pickle's code
    (torch.load with weights_only=True), never a list, an integer or complex tensor, a
    wrong shape or a non-finite value."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"policy file {path} does not exist")
    try:
        with open(path, "rb") as fh:
            data = fh.read(F.MAX_POLICY_BYTES + 1)  # a bound, not the file's claim, sizes the read
    except OSError as exc:
        raise BadInput(f"policy file {path} is not a readable torch state_dict ({exc.strerror})") from exc
    if len(data) > F.MAX_POLICY_BYTES:
        raise BadInput(f"policy file {path} is larger than {F.MAX_POLICY_BYTES} bytes; a 4-128-2 policy is about 8 KB")
    try:
        F.check_torch_zip(data, f"policy file {path}")
        sd = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except BadInput as exc:
        raise BadInput(f"{exc}; not a readable torch state_dict") from exc
    except Exception as exc:  # torch raises many types (UnpicklingError, RuntimeError, ...)
        raise BadInput(f"policy file {path} is not a readable torch state_dict ({exc.__class__.__name__})") from exc
    if not isinstance(sd, dict) or set(sd) != set(PARAM_SHAPES):
        got = sorted(map(str, sd)) if isinstance(sd, dict) else type(sd).__name__
        raise BadInput(f"policy file {path} is not a 4-128-2 state_dict: expected keys {sorted(PARAM_SHAPES)}, got {got}")
    allowed = "a dense float32 or float64 tensor"
    for key, shape in PARAM_SHAPES.items():
        v = sd[key]
        if not isinstance(v, torch.Tensor):
            raise BadInput(f"policy file {path}: {key} is a {type(v).__name__}; expected {allowed} of shape {shape}")
        if v.layout != torch.strided or v.dtype not in POLICY_DTYPES:
            raise BadInput(f"policy file {path}: {key} is a {v.layout} {v.dtype} tensor; expected {allowed}")
        F.check_tensor(v, f"policy file {path}: {key}")  # CPU data of exactly its size: no meta tensor, no bomb
        if tuple(v.shape) != shape:
            raise BadInput(f"policy file {path}: {key} has shape {tuple(v.shape)}, expected {shape}")
        if not bool(torch.isfinite(v).all()):
            raise BadInput(f"policy file {path}: {key} holds non-finite values (nan or inf); parameters must be finite")
    return {k: sd[k].detach().to(torch.float64).numpy()[None] for k in PARAM_SHAPES}


def load_policies(paths: list[Path]) -> dict[str, np.ndarray]:
    """Several policy.pt files (load_policy each) as one batch: row i is paths[i]."""
    policies = [load_policy(p) for p in paths]
    return {k: np.concatenate([pol[k] for pol in policies]) for k in PARAM_SHAPES}


def make_actor(params: dict[str, np.ndarray], mode: str, rng: np.random.Generator | None) -> Callable[[np.ndarray], int]:
    """obs -> action for one policy (the same network arithmetic as training's rollout)."""

    def act(obs: np.ndarray) -> int:
        gap = float(logit_gap(params, obs[None].astype(np.float64))[0])
        if mode == "greedy":
            return int(gap >= 0.0)
        assert rng is not None, "mode 'sample' needs a generator"
        return int(rng.random() < 1.0 / (1.0 + np.exp(-gap)))

    return act


def actor(policy: Path, mode: str = "greedy", seed: int = 0) -> Callable[[np.ndarray], int]:
    """obs -> action (0 or 1) for the policy.pt at `policy`: `greedy` takes the likelier
    action, `sample` draws from the policy (numpy's generator seeded with `seed`)."""
    if mode not in MODES:
        raise BadInput(f"mode {mode!r} is not allowed; allowed: {', '.join(MODES)}")
    return make_actor(load_policy(policy), mode, np.random.default_rng(seed) if mode == "sample" else None)
