"""The straightforward REINFORCE loop, as the paper's PyTorch code most likely was.

This is the PyTorch examples repository's ``reinforcement_learning/reinforce.py`` (Feb 2019)
in today's gymnasium API: per step one torch forward, a ``Categorical`` sample and one
gymnasium ``env.step``; one backward per episode. It is the *reference* the throughput
benchmarks measure the batched engine against; nothing in the pipeline trains with it.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical


def reference_train(episodes: int, gamma: float = 1.0, seed: int = 0, lr: float = 1e-2) -> list[int]:
    """Train one learner for `episodes` episodes; returns the steps of every episode."""
    torch.manual_seed(seed)
    policy = nn.Sequential(nn.Linear(4, 128), nn.ReLU(), nn.Linear(128, 2), nn.Softmax(dim=-1))
    optimizer = torch.optim.Adam(policy.parameters(), lr=lr)
    eps = np.finfo(np.float32).eps.item()
    env = gym.make("CartPole-v0")
    state, _ = env.reset(seed=seed)
    curve = []
    for _ in range(episodes):
        log_probs, rewards = [], []
        while True:
            probs = policy(torch.from_numpy(state).float().unsqueeze(0))
            m = Categorical(probs)
            action = m.sample()
            log_probs.append(m.log_prob(action))
            state, reward, terminated, truncated, _ = env.step(action.item())
            rewards.append(reward)
            if terminated or truncated:
                break
        state, _ = env.reset()
        R, returns = 0.0, []
        for r in reversed(rewards):
            R = r + gamma * R
            returns.insert(0, R)
        returns_t = torch.tensor(returns)
        returns_t = (returns_t - returns_t.mean()) / (returns_t.std() + eps)
        loss = torch.cat([-lp * g for lp, g in zip(log_probs, returns_t)]).sum()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        curve.append(len(rewards))
    return curve
