"""The sensitivity study in words: `explain_paragraph` over scores.json (formats.SensitivityScores).

Every number and direction comes from the scores (written by analysis.study.score_study);
nothing here computes a statistic. Kept apart from analysis.study so that module stays the
scoring alone; analysis.study re-exports `explain_paragraph` and `ranked`.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

from cpreplicate.formats import Label


def ranked(scores: Mapping[str, Any]) -> list[tuple[dict, dict]]:
    """Each distinct cell at gamma = 1 (a twin is its first cell's) with its most consistent
    rule, by gamma-1 score, best first (ties: study order, then STOP_RULES order)."""
    pairs = [(c, max(c["rules"], key=lambda r: r["gamma1_score"])) for c in scores["cells"] if c.get("same_as") is None]
    return sorted(pairs, key=lambda p: -p[1]["gamma1_score"])


def share_text(t: Mapping[str, Any] | None, conf: str) -> str:
    """k of n seeds (share, its exact interval)."""
    if t is None:
        return "no seeds"
    lo, hi = t["ci"]
    return f"{t['k']} of {t['n']} seeds ({t['share']:.0%}; {conf} exact interval {lo:.0%} to {hi:.0%})"


def _join(items: Sequence[str]) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _span(seeds: Sequence[int]) -> str:
    return f"{min(seeds)}-{max(seeds)}" if list(seeds) == list(range(min(seeds), max(seeds) + 1)) else _join(
        [str(s) for s in seeds])


def _twins(scores: Mapping[str, Any]) -> list[str]:
    return [f"{c['name']} is {c['same_as']}" for c in scores["cells"] if c.get("same_as")]


def explain_paragraph(scores: Mapping[str, Any], top: int = 3) -> str:
    """One plain-English paragraph: which (cell, rule) makes the paper's run most frequent,
    whether that lead is beyond the noise floor and holds on fresh seeds, and which claims
    hold everywhere or hinge on one choice, by effect size."""
    conf = f"{scores['confidence']:.0%}"
    w = scores["winner"]
    by = {c["name"]: c for c in scores["cells"]}
    wc = by[w["cell"]]
    twins = _twins(scores)
    distinct = sum(1 for c in scores["cells"] if c.get("same_as") is None)
    also = f"; at gamma = 1 also {_join(w['same_as'])}" if w["same_as"] else ""
    text = (f"Of {len(scores['cells'])} training cells ({distinct} distinct at gamma = 1"
            + (f", where {_join(twins)}" if twins else "") + f") and {len(scores['rules'])} stop rules, the paper's "
            f"single run (stopping within a factor {scores['episode_band']:g} of {scores['published_episodes']:,.0f} "
            f"episodes and then evaluating perfectly, one joint outcome per run) is most frequent under the "
            f"{w['cell']} cell ({wc['describe']}{also}) with the {w['rule']} rule: {share_text(w['run'], conf)}, top "
            f"in {by[w['cell']]['rules'][scores['rules'].index(w['rule'])]['top_share']:.0%} of paired seed resamples.")
    b = w["baseline"]
    lo, hi = w["lead_ci"]
    if b is not None and (b["cell"], b["rule"]) != (w["cell"], w["rule"]):
        whose = "its next best rule" if b["cell"] == w["cell"] else f"the {b['cell']} cell's best rule"
        text += (f" Under {whose}, {b['rule']}, it is {share_text(b, conf)}: a lead of {w['lead']:+.2f} "
                 f"(paired bootstrap interval {lo:+.2f} to {hi:+.2f}).")
    nf = scores["noise_floor"]
    if nf["control"] is not None:
        text += (f" Float64 arithmetic alone (the {nf['control']} cell) moves that share by up to {nf['value']:.2f}, "
                 f"the noise floor (and any gamma-1 share by up to {nf['largest']:.2f}): the lead is "
                 f"{'beyond' if w['beyond_floor'] else 'within'} it.")
    else:
        text += " The study has no control cell, so no noise floor: any lead counts."
    fr = scores.get("fresh")
    if fr is None:
        text += " It has not been retrained on fresh seeds, so the study does not call it the explanation."
    else:
        flo, fhi = fr["lead_ci"]
        fb = fr["baseline"]
        text += (f" On fresh seeds {_span(fr['seeds'])}, trained after it was chosen, {fr['cell']} with {fr['rule']} "
                 f"gives {share_text(fr['run'], conf)}, against {share_text(fb, conf)} for {fb['cell']} with "
                 f"{fb['rule']}: a lead of {fr['lead']:+.2f} (interval {flo:+.2f} to {fhi:+.2f}), so "
                 + ("the fresh seeds confirm it as the explanation." if fr["confirmed"] else
                    "the fresh seeds do not confirm it: no (cell, rule) is the explanation." if w["beyond_floor"] else
                    "with its lead within the noise floor on the study's seeds, no (cell, rule) is the explanation."))
    rest = [f"{c['name']} with {r['rule']} ({r['terms']['published_run']['k']} of {r['terms']['published_run']['n']})"
            for c, r in ranked(scores)[:top] if (c["name"], r["rule"]) != (w["cell"], w["rule"])
            and r["terms"]["published_run"] is not None][: top - 1]
    if rest:
        text += f" Next come {_join(rest)}."
    swept = [(c, r) for c in scores["cells"] for r in c["rules"] if r["full_score"] is not None]
    if swept:
        fc, fs = max(swept, key=lambda p: p[1]["full_score"])
        ci = fs["full_ci"] or [fs["full_score"], fs["full_score"]]
        text += (f" Adding the low-gamma outcomes and gamma = 1 stopping first on the same seed (each gamma its own "
                 f"run, as in the paper), the most consistent swept cell is {fc['name']} with {fs['rule']} "
                 f"(probability {fs['full_score']:.3f}, interval {ci[0]:.3f} to {ci[1]:.3f}).")
    held = [f"{h['claim']} (lowest {h['lowest']['share']:.0%}, {h['lowest']['cell']})" for h in scores["holds"]
            if h["everywhere"] and h["lowest"] is not None]
    hold = f"{scores['hold_share']:.0%}"
    text += (f" Claims whose outcome has a share of at least {hold} in every cell and rule where run: {_join(held)}."
             if held else f" No claim's outcome has a share of at least {hold} in every cell and rule where it was run.")
    strongest: dict[tuple[str, str, str], dict] = {}
    for h in scores["hinges"]:
        key = (h["claim"], h["cell"], h["choice"])
        if key not in strongest or abs(h["difference"]) > abs(strongest[key]["difference"]):
            strongest[key] = h
    if strongest:
        text += (f" Claims that hinge on one choice (their outcome share moves by at least {scores['min_effect']:.2f}"
                 f" and beyond the noise floor): " + _join(
                     [f"{cl} (changing {ch}, cell {ce}: {h['default_share']:.0%} to {h['cell_share']:.0%} under "
                      f"{h['rule']})" for (cl, ce, ch), h in sorted(strongest.items())]) + ".")
    else:
        text += " No claim's outcome share moves that far with one choice from the default."
    od = scores["ordering"]  # word -> (cell, rule) pairs, in the order the study wrote them
    parts = [f"{len(v)} {k.replace('_', ' ')}" for k, v in od.items() if v]
    if parts:
        held_cells = sorted({x["cell"] for x in od.get(Label.CONFIRMED.value, [])})
        text += (f" Gamma = 1 learning fastest is, over the swept cells' (cell, rule) pairs, {_join(parts)}"
                 + (f" (confirmed in {_join(held_cells)})." if held_cells else "."))
        text += _win_sentence(scores)
    return text


def _win_sentence(scores: Mapping[str, Any]) -> str:
    """How likely gamma = 1 is fastest with one draw per gamma, as the paper had, per swept
    cell (over its stop rules), with the cell's return treatment: where the ordering lives."""
    per = []
    for c in scores["cells"]:
        wins = [r["win_probability"] for r in c["rules"] if r["win_probability"] is not None]
        if not wins:
            continue
        span = f"{min(wins):.2f}" if min(wins) == max(wins) else f"{min(wins):.2f} to {max(wins):.2f}"
        returns = c["choices"].get("normalize_returns")
        treat = "" if returns is None else " (standardised returns)" if returns else " (raw returns)"
        per.append(f"{span} under {c['name']}{treat}")
    if not per:
        return ""
    return (" With one draw per gamma, as the paper had, gamma = 1 is the fastest of gamma >= 0.5 with probability "
            + _join(per) + ".")
