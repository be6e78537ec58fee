"""The report's section on the sensitivity study ("Which choices explain the paper"), from
data/sensitivity/scores.json: pre-formatted strings for the templates. The scoring is
analysis.study's; the paragraph analysis.study_text's."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from cpreplicate.analysis import study
from cpreplicate.analysis.prose import pct
from cpreplicate.analysis.verdict import LABELS
from cpreplicate.dataio import formats
from cpreplicate.dataio.formats import Label

# Short verdict labels, so a cell x claim table fits the page; the report prints the key.
VERDICT_ABBREV = {Label.CONFIRMED: "CF", Label.CONSISTENT: "CS", Label.CONTRADICTED: "X", Label.UNDETERMINED: "U",
                  Label.UNTESTABLE: "UT", Label.NOT_TESTED: "-"}
assert set(VERDICT_ABBREV) == set(LABELS)


def _score(x: float | None, ci: Sequence[float] | None) -> str:
    return "n/a" if x is None or ci is None else f"{x:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"


def _share(t: dict | None) -> str:
    """k/n (share) [exact interval]."""
    return "n/a" if t is None else f"{t['k']}/{t['n']} ({t['share']:.2f}) [{t['ci'][0]:.2f}, {t['ci'][1]:.2f}]"


def sensitivity_context(data_dir: Path, figures: Sequence[dict]) -> dict:
    """What the section "Which choices explain the paper" shows, from scores.json (written by
    the sensitivity study, cpreplicate.analysis.study); `ran` False with a sentence when it is absent."""
    path = Path(data_dir) / formats.SENSITIVITY_DIR / formats.SCORES_NAME
    figure = next((f for f in figures if f["name"] == "sensitivity"), None)
    if not path.is_file():
        return {"ran": False, "missing": f"The sensitivity study was not run ({path} not found).", "figure": None}
    scores = formats.load(formats.SensitivityScores, path).model_dump(mode="json")
    ranked = study.ranked(scores)
    top = [{"cell": c["name"] + "".join(f" = {t['name']}" for t in scores["cells"] if t["same_as"] == c["name"]),
            "describe": c["describe"], "rule": r["rule"],
            "gamma1": _share(r["terms"]["published_run"]), "top_share": f"{r['top_share']:.0%}",
            "full": _score(r["full_score"], r["full_ci"]),
            "km": "n/a" if r["km_cdf"] is None else f"{r['km_cdf']:.2f}",
            "verdicts": [VERDICT_ABBREV[v["verdict"]] for v in r["verdicts"]]} for c, r in ranked]
    per_rule = [{"cell": c["name"], "scores": [f"{r['gamma1_score']:.2f}" for r in c["rules"]]} for c in scores["cells"]]
    holds = [{"claim": h["claim"], "text": ("no per-seed outcome share judges it" if h["term"] is None else
                                             f"its outcome share is at least {scores['hold_share']:.2f} under every rule, "
                                             f"in all {h['cells_run']} cells where it was run" if h["everywhere"] else
                                             f"its outcome share is at least {scores['hold_share']:.2f} in every cell "
                                             f"only under {', '.join(h['rules'])}" if h["rules"] else
                                             f"under no rule is its outcome share at least {scores['hold_share']:.2f} in "
                                             "every cell")
                                            + ("" if h["lowest"] is None else f"; lowest {_share(h['lowest'])} "
                                               f"({h['lowest']['cell']}, {h['lowest']['rule']})")}
             for h in scores["holds"]]
    grouped: dict[str, list[str]] = {}  # one line per change, its rules listed
    for h in scores["hinges"]:
        grouped.setdefault(f"{h['claim']}: {h['default_share']:.2f} under {scores['default']}, {h['cell_share']:.2f} "
                           f"under {h['cell']} (changes {h['choice']}; difference {h['difference']:+.2f} "
                           f"[{h['difference_ci'][0]:+.2f}, {h['difference_ci'][1]:+.2f}]", []).append(h["rule"])
    hinges = [f"{line}; rules {', '.join(rules)})" for line, rules in grouped.items()]
    od = scores["ordering"]
    ordering = "; ".join(f"{k.replace('_', ' ')} in " + (", ".join(f"{e['cell']}/{e['rule']}" for e in od[k]) or "none")
                         for k in od)
    w, fr, nf = scores["winner"], scores["fresh"], scores["noise_floor"]
    confirm = [{"seeds": "study's", "run": _share(w["run"]), "baseline": _share(w["baseline"]),
                "lead": _score(w["lead"], w["lead_ci"]), "beyond": "yes" if w["beyond_floor"] else "no"}]
    if fr is not None:
        confirm.append({"seeds": f"fresh ({min(fr['seeds'])}-{max(fr['seeds'])})", "run": _share(fr["run"]),
                        "baseline": _share(fr["baseline"]), "lead": _score(fr["lead"], fr["lead_ci"]),
                        "beyond": "yes" if study.beyond(fr["lead"], nf["value"]) and fr["lead"] > 0 else "no"})
    return {
        "ran": True, "missing": "", "path": str(path), "figure": figure,
        "confidence": pct(scores["confidence"]), "resamples": str(scores["resamples"]),
        "band": f"{scores['episode_band']:g}", "published_episodes": f"{scores['published_episodes']:,.0f}",
        "best": scores["best"], "default": scores["default"],
        "claims": scores["claims"], "rules": scores["rules"],
        "key": ", ".join(f"{a} {v}" for v, a in VERDICT_ABBREV.items()),
        "top": top, "per_rule": per_rule, "holds": holds, "hinges": hinges, "ordering": ordering,
        "paragraph": study.explain_paragraph(scores),
        "winner": f"{w['cell']} / {w['rule']}",
        "baseline": "n/a" if w["baseline"] is None else f"{w['baseline']['cell']} / {w['baseline']['rule']}",
        "floor": f"{nf['value']:.2f}", "floor_largest": f"{nf['largest']:.2f}", "control": nf["control"] or "none", "min_effect": f"{scores['min_effect']:.2f}",
        "hold_share": f"{scores['hold_share']:.2f}", "confirm": confirm,
        "verdict": ("not retrained on fresh seeds" if fr is None else
                    "confirmed on fresh seeds" if fr["confirmed"] else "not confirmed on fresh seeds"),
    }
