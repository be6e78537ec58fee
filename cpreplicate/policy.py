"""The 4-128-2 ReLU/softmax policy's forward pass in numpy (float64 where the caller asks):
what training's numpy backend, the evaluation and the reference loop compute an action
from. Its parameters are the state_dict arrays of policy.pt ("0.weight" (128, 4),
"0.bias", "2.weight" (2, 128), "2.bias"; backprop.PARAM_SHAPES)."""

from __future__ import annotations

import numpy as np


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
