"""Synthetic sensitivity studies for the tests: cells whose answer is known."""

from __future__ import annotations

from collections.abc import Collection

import numpy as np

from cpreplicate.analysis.study import Cell, CellRun, Study
from cpreplicate.dataio.config import STOP_RULES

GAMMAS = (1.0, 0.99, 0.95, 0.9, 0.75, 0.5, 0.25, 0.1)
BUDGET = 10_000


def cell_run(gamma: float, stops: dict[int, int | None], perfect: bool | Collection[int] = True, budget: int = BUDGET,
             low_steps: int | None = None, base_steps: int = 20) -> CellRun:
    """Every rule fires at `stops[seed]` (None: never); a seed that fires evaluates at the cap
    if `perfect` (True: every seed; a collection: those seeds). Curves: `low_steps` every
    episode if given, else `base_steps` steps then 200 from the stop."""
    curves = {}
    for s, t in stops.items():
        if low_steps is not None:
            curves[s] = np.full(budget, low_steps, dtype=np.int64)
        else:
            c = np.full(budget, base_steps, dtype=np.int64)
            if t is not None:
                c[t - 1:] = 200
            curves[s] = c

    def cap(s: int) -> bool:
        return perfect if isinstance(perfect, bool) else s in perfect

    evals = {r: {s: [200 if cap(s) else 150] * 100 for s, t in stops.items() if t is not None} for r in STOP_RULES}
    return CellRun(gamma, budget, {r: dict(stops) for r in STOP_RULES}, curves, (), evals)


def cell(name: str, choices: dict, g1_stop: int | None, *, seeds: int = 20, perfect: bool | Collection[int] = True,
         swept: bool = False, step: int = 300, swept_seeds: int = 10, stops: dict[int, int | None] | None = None,
         base_steps: int = 20, first_seed: int = 0) -> Cell:
    """gamma-1 seeds first_seed.. stop at g1_stop + 10 * seed (or as `stops` says); swept cells
    also get every gamma of GAMMAS, with stops growing by `step` per gamma below 1 down to 0.5,
    and 0.25 / 0.1 never learning. `base_steps` changes the curves only (not the outcomes)."""

    def jitter(s: int) -> int | None:
        return stops[s] if stops is not None else None if g1_stop is None else g1_stop + 10 * s

    seed_ids = range(first_seed, first_seed + seeds) if stops is None else sorted(stops)
    runs = {1.0: cell_run(1.0, {s: jitter(s) for s in seed_ids}, perfect, base_steps=base_steps)}
    if swept:
        for i, g in enumerate(GAMMAS[1:], start=1):
            if g >= 0.5:
                t = {s: jitter(s) for s in range(swept_seeds)}
                runs[g] = cell_run(g, {s: None if v is None else v + step * i for s, v in t.items()}, perfect)
            else:
                runs[g] = cell_run(g, dict.fromkeys(range(swept_seeds)), perfect,
                                   low_steps=10 if g < 0.2 else 60)
    return Cell(name, f"synthetic {name}", choices, runs)


DEFAULT = {"optimizer": "adam", "lr": 1e-2, "normalize_returns": True}


def study(control: str | None = None, fresh: dict[str, CellRun] | None = None, **cells: Cell) -> Study:
    return Study(dict(cells), default=next(iter(cells)), best=None, control=control, fresh=fresh or {})
