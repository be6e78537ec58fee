"""The stop rules (config.STOP_RULES) over a learner's episodes: Gym's window, the EMAs and
the perfect run; one implementation serves training and the readers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cpreplicate.dataio.config import STOP_RULES
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, PERFECT_RUN, SOLVE_THRESHOLD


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
        new: list[str] = [r for r in STOP_RULES if holds[r] and r not in self.fired]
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


SOLVED_STOPS = (*STOP_RULES, "all")  # stops that mean a learner met its rule (for progress)
SNAPSHOT_STOPS = ("none", "all")  # stops under which every rule's firing saves the policy
