"""How verdicts write numbers: percentages, fixed decimals, intervals, p-values, censored
values and "how many seeds would decide"."""

from __future__ import annotations

import math
from typing import Sequence

from cpreplicate.analysis.verdict import DECIDE_LIMIT


def pct(confidence: float) -> str:
    return f"{confidence * 100:g}%"


def fmt(x: float | None, digits: int = 2) -> str:
    if x is None:
        return "n/a"
    x = float(x)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}f}"


def fmt_ci(ci: Sequence[float], digits: int = 2) -> str:
    return f"[{fmt(ci[0], digits)}, {fmt(ci[1], digits)}]"


def fmt_p(p: float) -> str:
    return f"{p:.3g}" if p >= 1e-3 else f"{p:.1e}"


def unsolved(x: float, digits: int = 1, budget: float | None = None) -> str:
    """A time to solve, or "unsolved" for a censored (+inf) one."""
    if math.isinf(x):
        return "unsolved" if budget is None else f"unsolved (> {budget:g})"
    return fmt(x, digits)


def decide_text(n: int | None, unit: str = "seeds", now: int | None = None) -> str:
    """How many `unit` would decide an inconclusive test (None: none up to DECIDE_LIMIT)."""
    if n is None:
        return f"no number of {unit} up to {DECIDE_LIMIT:,} would decide at the observed rate"
    return f"about {n} {unit} would decide at the observed rate" + (f" (now {now})" if now is not None else "")


def diverged_note(diverged: Sequence[tuple[float, Sequence[int]]]) -> str:
    """A sentence naming the diverged seeds among a verdict's values, or ""."""
    groups = [(g, sorted(set(s))) for g, s in sorted(diverged, reverse=True) if s]
    if not groups:
        return ""
    n = sum(len(s) for _, s in groups)
    listing = "; ".join(f"gamma {g!r}: seed{'s' if len(s) > 1 else ''} {', '.join(map(str, s))}" for g, s in groups)
    return (f" The values include {n} diverged seed{'s' if n > 1 else ''} (parameters became non-finite in "
            f"training; counted as not solved, evaluated with the last finite parameters): {listing}.")
