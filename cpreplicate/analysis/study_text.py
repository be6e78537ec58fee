"""The sensitivity study in words: `explain_paragraph` over scores.json (formats.SensitivityScores).

Every number and direction comes from the scores (written by analysis.study.score_study);
nothing here computes a statistic. Kept apart from analysis.study so that module stays the
scoring alone; analysis.study re-exports `explain_paragraph` and `ranked`.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence


def ranked(scores: Mapping[str, Any]) -> list[tuple[dict, dict]]:
    """Each distinct cell at gamma = 1 (a twin is its first cell's) with its most consistent
    rule, by gamma-1 score, best first (ties: study order, then STOP_RULES order)."""
    pairs = [(c, max(c["rules"], key=lambda r: r["gamma1_score"])) for c in scores["cells"] if c.get("same_as") is None]
    return sorted(pairs, key=lambda p: -p[1]["gamma1_score"])


def share_text(t: Mapping[str, Any] | None, conf: str = "") -> str:
    """k of n seeds (share, its exact interval); `conf` names the level where first said."""
    if t is None:
        return "no seeds"
    lo, hi = t["ci"]
    return f"{t['k']} of {t['n']} seeds ({t['share']:.0%}, {conf + ' CI ' if conf else ''}{lo:.0%} to {hi:.0%})"


def _join(items: Sequence[str]) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _span(seeds: Sequence[int]) -> str:
    return f"{min(seeds)}-{max(seeds)}" if list(seeds) == list(range(min(seeds), max(seeds) + 1)) else _join(
        [str(s) for s in seeds])


def explain_paragraph(scores: Mapping[str, Any]) -> str:
    """One plain-English paragraph: which (cell, rule) makes the paper's run most frequent,
    whether its lead is beyond the noise floor and holds on fresh seeds, and which claims
    hold everywhere or hinge on one choice, by effect size. Every number comes from `scores`."""
    conf = f"{scores['confidence']:.0%}"
    w, nf, fr = scores["winner"], scores["noise_floor"], scores.get("fresh")
    by = {c["name"]: c for c in scores["cells"]}
    twins = [f"{c['name']} is {c['same_as']}" for c in scores["cells"] if c.get("same_as")]
    distinct = sum(1 for c in scores["cells"] if c.get("same_as") is None)
    top = by[w["cell"]]["rules"][scores["rules"].index(w["rule"])]["top_share"]
    text = (f"Of {len(scores['cells'])} training cells ({distinct} distinct at gamma = 1"
            + (f": {_join(twins)} there" if twins else "") + f") and {len(scores['rules'])} stop rules, the paper's "
            f"run (stopping within a factor {scores['episode_band']:g} of {scores['published_episodes']:,.0f} episodes "
            f"and then evaluating perfectly, one joint outcome per run) is most frequent under {w['cell']} "
            f"({by[w['cell']]['describe']}) with the {w['rule']} rule: {share_text(w['run'], conf)}, top in "
            f"{top:.0%} of paired seed resamples.")
    b = w["baseline"]
    floor = (f"the noise floor of {nf['value']:.2f} that float64 arithmetic alone produces" if nf["control"] is not None
             else "a noise floor of 0 (the study has no control cell)")
    if b is not None and (b["cell"], b["rule"]) != (w["cell"], w["rule"]):
        whose = "Its next best rule" if b["cell"] == w["cell"] else f"The {b['cell']} cell's best rule"
        lo, hi = w["lead_ci"]
        text += (f" {whose}, {b['rule']}, gives {share_text(b)}: a lead of {w['lead']:+.2f} ({lo:+.2f} to {hi:+.2f}), "
                 f"{'beyond' if w['beyond_floor'] else 'within'} {floor}.")
    if fr is None:
        text += " It has not been retrained on fresh seeds, so the study does not call it the explanation."
    else:
        flo, fhi = fr["lead_ci"]
        text += (f" On fresh seeds {_span(fr['seeds'])}, {fr['cell']} with {fr['rule']} gives {share_text(fr['run'])} "
                 f"and {fr['baseline']['cell']} {share_text(fr['baseline'])}: a lead of {fr['lead']:+.2f} "
                 f"({flo:+.2f} to {fhi:+.2f}), so "
                 + ("the fresh seeds confirm it as the explanation." if fr["confirmed"] else
                    "the fresh seeds do not confirm it: no (cell, rule) is the explanation." if w["beyond_floor"] else
                    "with its lead within the noise floor on the study's seeds, no (cell, rule) is the explanation."))
    swept = [(c, r) for c in scores["cells"] for r in c["rules"] if r["full_score"] is not None]
    if swept:
        fc, fs = max(swept, key=lambda p: p[1]["full_score"])
        ci = fs["full_ci"] or [fs["full_score"], fs["full_score"]]
        text += (f" With the low-gamma outcomes and gamma = 1 stopping first, the most consistent swept cell is "
                 f"{fc['name']} with {fs['rule']} (probability {fs['full_score']:.3f}, {ci[0]:.3f} to {ci[1]:.3f}).")
    held = [h["claim"] for h in scores["holds"] if h["everywhere"]]
    hold = f"{scores['hold_share']:.0%}"
    text += (f" The paper's outcome has a share of at least {hold} in every cell and rule for {_join(held)}." if held
             else f" No claim's outcome has a share of at least {hold} in every cell and rule.")
    strongest: dict[tuple[str, str, str], dict] = {}
    for h in scores["hinges"]:
        key = (h["choice"], h["cell"], h["claim"])
        if key not in strongest or abs(h["difference"]) > abs(strongest[key]["difference"]):
            strongest[key] = h
    choices = sorted({(ch, ce) for ch, ce, _ in strongest})
    if choices:
        text += (f" One choice moves an outcome share by at least {scores['min_effect']:.2f}, beyond the floor: " + "; ".join(
            f"{ch} (cell {ce}) for " + _join([f"{cl} ({h['default_share']:.0%} to {h['cell_share']:.0%})"
                                              for (c2, e2, cl), h in sorted(strongest.items()) if (c2, e2) == (ch, ce)])
            for ch, ce in choices) + ".")
    else:
        text += " No claim's outcome share moves that far with one choice from the default."
    return text
