"""Each learner's random streams, from its seed alone: the environment's resets, its
action sampling and its dropout masks, and the seed of its initial parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium.utils import seeding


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
