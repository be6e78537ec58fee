"""Playing CartPole-v0 episodes with an actor: the one loop the baseline controllers, the
evaluation's reference path and the leader's DQN evaluation share (the task's, not a stage's)."""

from __future__ import annotations

import warnings
from typing import Callable, Sequence

import gymnasium as gym
import numpy as np

from cpreplicate.task.cartpole import ENV_ID


def run_episodes(act: Callable[[np.ndarray], int], env_seeds: Sequence[int]) -> list[int]:
    """Play one CartPole-v0 episode per entry of ``env_seeds`` (``env.reset(seed=...)``),
    choosing every action with ``act(obs)``; return each episode's return (1..200).

    ``obs`` is gymnasium's float32 observation of shape (4,); ``act`` must return 0 or 1."""
    with warnings.catch_warnings():
        # gymnasium flags v0 as out of date; the paper's 200-step, 195-threshold v0 is the point.
        warnings.filterwarnings("ignore", message=".*CartPole-v0 is out of date.*")
        env = gym.make(ENV_ID)
    returns: list[int] = []
    try:
        for env_seed in env_seeds:
            obs, _ = env.reset(seed=int(env_seed))
            total = 0.0
            done = False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(int(act(obs)))
                total += float(reward)
                done = terminated or truncated
            returns.append(int(round(total)))
    finally:
        env.close()
    return returns
