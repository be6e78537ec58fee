"""The straightforward REINFORCE loop, as the paper's PyTorch code most likely was.

This is the PyTorch examples repository's ``reinforcement_learning/reinforce.py`` (Feb 2019)
in today's gymnasium API: per step one torch forward, a ``Categorical`` sample and one
gymnasium ``env.step``; one backward per episode. It is the *reference* the throughput
benchmarks measure the batched engine against, and the leader stage runs it to Gym's rule
on a few seeds (`reference_until_solved`) so that its wall time and stable-baselines3's are
taken on equal terms: both straightforward per-step loops on this machine. Nothing in the
pipeline's REINFORCE results is trained with it.
"""

from __future__ import annotations

import time
import warnings
from typing import Generator

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical

from cpreplicate.task.cartpole import ENV_ID, GYM_WINDOW, SOLVE_THRESHOLD


def reference_episodes(gamma: float = 1.0, seed: int = 0, lr: float = 1e-2) -> Generator[int, None, None]:
    """Train one learner episode after episode, without end; yields each episode's steps."""
    torch.manual_seed(seed)
    policy = nn.Sequential(nn.Linear(4, 128), nn.ReLU(), nn.Linear(128, 2), nn.Softmax(dim=-1))
    optimizer = torch.optim.Adam(policy.parameters(), lr=lr)
    eps = np.finfo(np.float32).eps.item()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*CartPole-v0 is out of date.*")
        env = gym.make(ENV_ID)
    state, _ = env.reset(seed=seed)
    try:
        while True:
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
            R, returns = 0.0, list[float]()
            for r in reversed(rewards):
                R = float(r) + gamma * R
                returns.insert(0, R)
            returns_t = torch.tensor(returns)
            returns_t = (returns_t - returns_t.mean()) / (returns_t.std() + eps)
            loss = torch.cat([-lp * g for lp, g in zip(log_probs, returns_t)]).sum()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            yield len(rewards)
    finally:
        env.close()


def reference_train(episodes: int, gamma: float = 1.0, seed: int = 0, lr: float = 1e-2) -> list[int]:
    """Train one learner for `episodes` episodes; returns the steps of every episode."""
    gen = reference_episodes(gamma, seed, lr)
    curve = [next(gen) for _ in range(episodes)]
    gen.close()
    return curve


def reference_until_solved(max_episodes: int, gamma: float = 1.0, seed: int = 0,
                           lr: float = 1e-2) -> tuple[list[int], list[float], float]:
    """Train one learner until Gym's rule is met (the last 100 episodes average >= 195, the
    stop rule of the engine's `stop: gym`) or `max_episodes` are played. Returns the steps
    of every episode, the wall seconds since the start at the end of each, and the total."""
    started = time.perf_counter()
    gen = reference_episodes(gamma, seed, lr)
    curve: list[int] = []
    elapsed: list[float] = []
    window = 0
    for steps in gen:
        curve.append(steps)
        elapsed.append(time.perf_counter() - started)
        window += steps - (curve[-GYM_WINDOW - 1] if len(curve) > GYM_WINDOW else 0)
        if len(curve) >= GYM_WINDOW and window >= GYM_WINDOW * SOLVE_THRESHOLD:
            break
        if len(curve) >= max_episodes:
            break
    gen.close()
    return curve, elapsed, time.perf_counter() - started
