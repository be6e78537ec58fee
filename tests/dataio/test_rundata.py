"""The run-level numbers that dvc metrics and the plots show (rundata)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from cpreplicate.dataio import rundata


def _summary(solved: list[int | None], budget: int = 1000, diverged: tuple[int, ...] = ()) -> SimpleNamespace:
    seeds = {str(i): SimpleNamespace(solved_gym=s, stopped="diverged" if i in diverged else ("gym" if s is not None else "max_episodes"))
             for i, s in enumerate(solved)}
    return SimpleNamespace(seeds=seeds, params={"max_episodes": budget})


def test_solved_share_counts_seeds_by_episodes_trained():
    s = _summary([0, 50, None, 400])  # Gym's rule fires 100 episodes after solved_gym
    assert rundata.solved_share(s, [99, 100, 150, 499, 500, 1000]) == [0.0, 0.25, 0.5, 0.5, 0.75, 0.75]
    assert rundata.solved_share(None, [100]) == []


def test_median_ranks_unsolved_last_and_is_infinite_among_them():
    assert rundata.median_to_solve(_summary([10, 30, None])) == 30.0
    assert rundata.median_to_solve(_summary([10, 30, None, None])) == math.inf  # the middle is unsolved
    assert rundata.median_to_solve(_summary([10, 20, 40, None])) == 30.0
    assert math.isnan(rundata.median_to_solve(None))


def test_run_metrics_are_few_and_null_where_undefined():
    m = rundata.run_metrics(_summary([10, 30, None, None], diverged=(3,)), None)
    assert m == {"solved": 0.5, "median_ep": None, "return": None}
    across = SimpleNamespace(mean=187.256)
    ev = SimpleNamespace(modes={"sample": SimpleNamespace(across_seeds=across)})
    m = rundata.run_metrics(_summary([10, 30, 50]), ev)
    assert m == {"solved": 1.0, "median_ep": 30.0, "return": pytest.approx(187.3)}
