"""The replication report: paper/report.md and paper/report.tex from one shared context, and
the per-seed tables it points to, paper/seeds.md and paper/seeds.tex.

The report has the shape of a ReScience C / ML Reproducibility Challenge paper: a summary
(scope, each claim in a plain sentence with its verdict, what the sensitivity study says
explains the differences), the claims with their kinds, the method, one subsection per claim
(published, ours, verdict, what the check could detect, its figures: published.yaml's
`figures`, each drawn at the first claim naming it; a claim row's `tables` holds any further
table of its subsection), what goes beyond the paper, the limitations and the appendices.

`build_context` reads the data tree (through cpreplicate.dataio.rundata; formats:
docs/formats.md), the published numbers (params report.published: paper/published.yaml), the
params and the figures stage's manifest (paper/figures/manifest.json), decides every claim's
verdict with cpreplicate.analysis (claims.decide on the data tree's evidence), and returns
plain, pre-formatted strings; the two Jinja2 templates in
paper/templates/ only lay them out (the tables come from cpreplicate.analysis.tables, the
provenance from cpreplicate.analysis.provenance, verdict stability from
cpreplicate.analysis.stability). No published number is written here. The report does
not import cpreplicate.stages.figures (nor matplotlib): what the figures are is the manifest's.
"""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path
from typing import Any, Sequence

from cpreplicate.dataio import formats
from cpreplicate.analysis import claims, stability
from cpreplicate.analysis.gather import RunEvidence
from cpreplicate.analysis.loading import load_published, load_reference_timing
from cpreplicate.analysis.prose import fmt_p, pct
from cpreplicate.analysis.provenance import (
    load_errata,
    provenance,
)
from cpreplicate.analysis.seeds import iqm_table, iqm_table_rows
from cpreplicate.analysis.study_section import sensitivity_context
from cpreplicate.analysis.tables import (
    RawLatex,
    _max_cp_width,
    appendix_tables,
    baseline_rows,
    choice_rows,
    collapse_rows,
    figure_rows,
    leader_rows,
    place_figures,
    sweep_rows,
)
from cpreplicate.analysis.tables import field_docs as field_docs
from cpreplicate.analysis.verdict import (
    CLAIM_KINDS,
    COLLAPSE_STEPS,
    HARDWARE_FACTOR,
    LABELS,
    NEVER_BALANCES_MAX_MEAN,
    RULES,
    TESTABLE,
    Verdict,
)
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, SOLVE_THRESHOLD
from cpreplicate.dataio.config import (
    Params,
    gamma_dirname,
    load_params,
)
from cpreplicate.errors import BadInput
from cpreplicate.dataio.files import write_json_atomic, write_text_atomic
from cpreplicate.dataio.formats import Label
from cpreplicate.dataio.rundata import expected_configs
from cpreplicate.dataio.rundata import (
    REPRESENTATIVE_RULE,
    MissingInput,
    RunData,
    missing_inputs,
    refuse_partial,
    run_metrics,
)
from cpreplicate.dataio.rundata import representative_seed as representative_seed  # one definition (rundata)
from cpreplicate.analysis.stats import holm, min_rank_n

# =========================================================================================
# Context pieces
# =========================================================================================


def _ids(rows: Sequence[dict]) -> str:
    return ", ".join(r["id"] for r in rows)


def scope_text(run: RunData, sweep_train: Sequence[dict], baselines: Sequence[dict], leader: Sequence[dict],
               sensitivity: dict, n_claims: int) -> str:
    """The summary's first paragraph: what was re-run, every count from the data."""
    by_count: dict[str, list[str]] = {}
    for r in sweep_train:
        if r["seeds"] != Label.NOT_RUN:
            by_count.setdefault(r["seeds"], []).append(r["gamma"])
    seeds = "; ".join(f"{n} {'seeds ' if i == 0 else ''}at gamma {', '.join(gs)}"
                      for i, (n, gs) in enumerate(by_count.items()))
    parts = [f"This report checks the {n_claims} claims of the paper's Sections 4 and 5 against a re-run of every "
             f"experiment: REINFORCE at {sum(map(len, by_count.values()))} discount factors ({seeds or 'none'}), where the "
             "paper trained one run each"]
    if baselines:
        trials = " or ".join(sorted({b["trials"] for b in baselines}))
        parts.append(f"the physics baseline and {len(baselines) - 1} other hand-made controllers, {trials} trials each"
                     if len(baselines) > 1 else f"the baseline controller, {trials} trials")
    if leader:
        lb = [r for r in leader if r["config"] == "leaderboard"]
        others = [f"{r['config']} ({r['algorithm']})" for r in leader if r["config"] != "leaderboard"]
        parts.append("the Gym leaderboard's DQN" + (f" ({lb[0]['runs']} runs)" if lb else "")
                     + (" beside " + ", ".join(others) if others else ""))
    if sensitivity.get("ran"):
        parts.append(f"and a sensitivity study of {len(sensitivity['per_rule'])} cells of the choices the paper leaves "
                     f"unsaid under {len(sensitivity['rules'])} stop rules")
    return "; ".join(parts) + "."


def limitation_items(claim_rows: Sequence[dict], alpha: float, leader: Sequence[dict], provenance: dict,
                     sensitivity: dict) -> list[str]:
    """What the verdicts cannot say, each item from the data."""
    items = []
    und = [c for c in claim_rows if c["verdict"] == Label.UNDETERMINED]
    if und:
        items.append(f"{len(und)} of the {len(claim_rows)} claims are {Label.UNDETERMINED} with these seeds ({_ids(und)}): "
                     "neither the claim nor its negation is rejected, or the check could not have contradicted it. Each "
                     "one's 'could detect' says what it would have flagged and how many seeds would decide.")
    single = [c for c in claim_rows if c["kind"] == "single-run"]
    if single:
        items.append(f"The paper reports one run per gamma, so its {len(single)} single-run claims ({_ids(single)}) are judged by "
                     f"where that run falls among ours: such a claim can be {Label.CONSISTENT} or {Label.CONTRADICTED}, "
                     f"never {Label.CONFIRMED} (except a published mean, by an equivalence test).")
    lost = [c for c in claim_rows if c.get("holm") is not None and c["verdict"] in (Label.CONFIRMED, Label.CONTRADICTED)
            and c["holm"] > alpha]
    if lost:
        items.append(f"Each claim is tested at alpha = {alpha:.3g} on its own; under Holm's adjustment over every test "
                     f"{len(lost)} decided verdict{'s' if len(lost) != 1 else ''} ({_ids(lost)}) would be "
                     f"{Label.UNDETERMINED} (Method).")
    hw = [c for c in claim_rows if c["kind"] == "hardware"]
    if hw:
        items.append(f"The {len(hw)} wall-time claims ({_ids(hw)}) are not tests: they say whether a straightforward loop on "
                     f"a machine {HARDWARE_FACTOR[0]:g} to {HARDWARE_FACTOR[1]:g} times slower than this one takes the "
                     "published time.")
    unsolved = [r for r in leader if r["n"] and not r["k"]]
    if unsolved:
        items.append("No run of " + ", ".join(f"{r['config']} ({r['algorithm']}, {r['runs']} runs)" for r in unsolved)
                     + " met Gym's rule within its budget: the Section 4.2 comparisons with it rest on censored runs.")
    if provenance["leader_arithmetic"].startswith("native"):
        items.append("The leader stage ran with this CPU's native torch kernels: its outputs reproduce only on CPUs of the "
                     "same vector instruction sets (Provenance).")
    if sensitivity.get("ran"):
        items.append(f"The sensitivity study covers {len(sensitivity['per_rule'])} cells and {len(sensitivity['rules'])} "
                     "stop rules; a choice outside that grid is untested.")
    untested = [c for c in claim_rows if not c["ran"]]
    if untested:
        items.append(f"{len(untested)} claim{'s' if len(untested) != 1 else ''} could not be tested, "
                     f"their data being absent: {_ids(untested)}.")
    if provenance["dirty"]:
        items.append(f"The code had uncommitted changes when this report was written ({provenance['dirty']}).")
    return items


# =========================================================================================
# Partial reports
# =========================================================================================


def report_inputs(data_dir: Path | str, paper_dir: Path | str, params: Params, gammas: Sequence[float],
                  reference_timing: Path | str | None) -> list[MissingInput]:
    """What the report needs that is absent: per gamma its training run and evaluation, the
    baselines of baseline.controllers, the leader runs, the sensitivity scores, the figures'
    manifest (<paper_dir>/figures/manifest.json) and the reference loop's timing."""
    out = missing_inputs(data_dir, gammas, controllers=params.baseline.controllers,
                         leader_configs=expected_configs(params), evaluations=True, baseline_metrics=True,
                         sensitivity=True)
    manifest = Path(paper_dir) / "figures" / formats.MANIFEST_NAME
    if not manifest.is_file():
        out.append(MissingInput("no figures", manifest))
    if reference_timing is not None and not Path(reference_timing).is_file():
        out.append(MissingInput("no reference-loop timing", Path(reference_timing)))
    return out


def partial_text(missing: Sequence[MissingInput], untested: Sequence[dict]) -> str:
    """The sentences at the top of a partial report ("" for a complete one): what is missing
    (the report was written with --allow-partial) and which claims have no data."""
    if not missing and not untested:
        return ""
    parts = []
    if missing:
        parts.append(f"Written with --allow-partial: {len(missing)} input{'s are' if len(missing) != 1 else ' is'} "
                     "missing: " + "; ".join(map(str, missing)) + ".")
    if untested:
        n = len(untested)
        parts.append(f"{n} claim{'s have' if n != 1 else ' has'} no data and {'are' if n != 1 else 'is'} marked "
                     f"{Label.NOT_TESTED}: " + ", ".join(c["id"] for c in untested) + ".")
    return " ".join(parts)


def multiplicity_text(rows: list[dict], alpha: float) -> str:
    """The report-wide statement on multiple comparisons. Sets each row's "p": its test's p-value
    and, as a sensitivity, Holm's step-down adjustment over every claim whose verdict rests on a
    test p-value (stats.holm); says which decided verdicts would not keep their word under it.
    "p_sentence" says the same in words (the LaTeX report's prose)."""
    family = [r for r in rows if r["p_value"] is not None]
    adjusted = holm([r["p_value"] for r in family])
    for r in rows:
        r["p"], r["p_sentence"] = "no test", "no test p-value"
    for r, a in zip(family, adjusted):
        r["p"] = f"{fmt_p(r['p_value'])} (Holm {fmt_p(a)})"
        r["p_sentence"] = f"p = {fmt_p(r['p_value'])}, Holm-adjusted {fmt_p(a)}"
        r["holm"] = a
    decided = [r for r in family if r["verdict"] in (Label.CONFIRMED, Label.CONTRADICTED)]
    lost = [r for r in decided if r["holm"] > alpha]
    m = len(family)
    text = (f"Each claim is judged on its own at alpha = {alpha:.3g}, without a correction for the {m} claims whose verdict "
            "rests on a test: each is a separate statement of the paper, which a reader asks about on its own, and a "
            "check that makes several comparisons corrects within itself (Bonferroni or Holm over its gammas). So "
            f"across the report about {m * alpha:.1f} of the {m} tests would reject by chance if every null held. As a "
            f"sensitivity the checklist's p column gives each test's p-value and Holm's step-down adjustment over the {m} "
            f"(familywise error {alpha:.3g}): ")
    if not decided:
        return text + "no verdict here is decided by a test."
    if not lost:
        return text + f"every verdict decided by a test (confirmed or contradicted; {len(decided)}) keeps its word under it."
    kept = len(decided) - len(lost)
    return (text + f"{kept} of the {len(decided)} verdicts decided by a test (confirmed or contradicted) "
            + ("keeps its" if kept == 1 else "keep their") + " word under it; "
            + ", ".join(f"{r['id']} ({r['verdict']}, Holm p {fmt_p(r['holm'])})" for r in lost)
            + f" would be {Label.UNDETERMINED}.")


# =========================================================================================
# The context
# =========================================================================================


def fresh_tree(data_dir: Path | str, gammas: Sequence[float] | None) -> RunData | None:
    """The fresh seed set's data tree (<data_dir>/fresh: its train/ and eval/, validated as the
    first set's), or None when it is absent."""
    root = Path(data_dir) / stability.FRESH_DIR
    if not root.is_dir():
        return None
    tree = RunData(root, gammas)
    tree.check_all()
    return tree if tree.gammas() else None


def build_context(
    data_dir: Path | str,
    params: Params,
    published_path: Path | str | None = None,
    figures_dir: Path | str = Path("paper/figures"),
    *,
    params_path: Path | str | None = None,
    paper_dir: Path | str | None = None,
    errata_path: Path | str | None = None,
    repo_dir: Path | str | None = None,
    reference_timing: Path | str | None = None,
    gammas: Sequence[float] | None = None,
    missing: Sequence[MissingInput] = (),
) -> dict:
    """Everything both report templates show, as pre-formatted strings.

    published_path defaults to params report.published. paper_dir (default:
    published_path's folder) is where the report is written; figure
    paths are relative to it. errata_path defaults to <paper_dir>/errata.yaml. repo_dir
    (default: the working directory) is the git checkout whose code state is reported.
    reference_timing is the reference loop's measured time per step (hardware claims);
    None or absent: those claims say "not run". gammas: report on these only (the data's
    other gammas are left out); default every gamma of train.gammas and of the data.
    missing: the inputs known to be absent (`report_inputs`), named at the top.

    A claim whose check found no data is "not tested" (Label.NOT_TESTED); when one is, or
    an input is missing, `partial` says so (the templates put it at the top)."""
    run = RunData(data_dir, gammas)
    run.check_all()
    published_path = Path(published_path if published_path is not None else params.report.published)
    pub = load_published(published_path)
    paper_dir = Path(paper_dir) if paper_dir is not None else published_path.parent
    figures_dir = Path(figures_dir)
    errata_path = Path(errata_path) if errata_path is not None else paper_dir / "errata.yaml"
    confidence = params.report.confidence

    timing_path = Path(reference_timing) if reference_timing is not None else None
    ref_timing = load_reference_timing(timing_path)

    def make_evidence(tree: Any) -> RunEvidence:
        return RunEvidence(tree, pub, confidence, ref_timing, str(timing_path) if timing_path else "")

    evidence = make_evidence(run)
    claim_rows: list[dict[str, Any]] = []
    headline: list[dict[str, Any]] = []
    verdicts: dict[str, Verdict] = {}
    for i, c in enumerate(pub.claims, 1):
        v = verdicts[c.id] = claims.decide(c, evidence)
        ran = v.ran  # False only from verdict.not_run, whose verdict is NOT_TESTED (Verdict checks both agree)
        label = v.verdict
        printed = c.printed if c.printed is not None else c.value if c.value is not None else ""
        what = c.what if c.what is not None else c.id
        row: dict[str, Any] = {"no": f"C{i}", "id": c.id, "section": c.section, "what": what,
               "plain": c.plain if c.plain is not None else what, "figure_names": list(c.figures),
               # further tables of a claim's subsection: {"title", "caption", "header": [...], "rows": [[...]]}
               "tables": [],
               "quote": " ".join(c.quote.split()), "kind": c.kind, "check": c.check or "",
               "parents": ", ".join(c.parents) or "none",
               "testable": c.kind in TESTABLE, "verdict": label.value, "ran": ran,
               "reproduced": v.reproduced, "difference": v.difference, "evidence": v.evidence, "detect": v.detect,
               "sensitivity": "; ".join(f"{t}: {r}" for t, r in v.sensitivity) or "n/a",
               "published": str(printed) or "stated, no number", "p_value": v.p if ran else None}
        claim_rows.append(row)
        if c.value is not None:
            headline.append(row)
    # verdict stability (issue 21, item 7): each population verdict across training seeds decided
    # again on the fresh seeds and on seed-bootstrap resamples; one that flips is undetermined
    fresh_run = fresh_tree(data_dir, gammas)
    found = stability.assess(pub.claims, verdicts, run, fresh_run, make_evidence,
                             resamples=params.report.stability_resamples, seed=params.report.stability_seed)
    for row in claim_rows:
        st = found.get(row["id"])
        row["stability"] = st.text() if st is not None else "n/a (not a population claim across training seeds)"
        row["first_verdict"] = row["verdict"]
        if st is not None and st.first.value == row["verdict"]:
            row["verdict"] = st.final.value
            row["evidence"] += st.sentence()
        row["first_set_note"] = (f" (the first set's verdict, {row['first_verdict']}, flips on fresh seeds)"
                                 if row["verdict"] != row["first_verdict"] else "")
    fresh_text = stability.fresh_set_text(params.report, params.train)
    multiplicity = multiplicity_text(claim_rows, 1.0 - confidence)  # adds each row's "p" (with Holm's)
    tested = [c for c in claim_rows if c["testable"]]
    # the tally: every claim, each word counted on its own (a "consistent" that could have been
    # "contradicted" is not added to a "confirmed"), and "not tested" where data are absent
    counts = {k.value: sum(c["verdict"] == k for c in claim_rows) for k in LABELS}
    tests_counts = {k.value: sum(c["verdict"] == k for c in tested) for k in LABELS}
    untested = [c for c in claim_rows if not c["ran"]]
    kinds_count = {k: sum(c["kind"] == k for c in claim_rows) for k in CLAIM_KINDS}

    gammas = (sorted({float(g) for g in gammas}, reverse=True) if gammas is not None
              else sorted(set(float(g) for g in params.train.gammas) | set(run.gammas()), reverse=True))
    sweep_train, sweep_eval = sweep_rows(run, gammas, confidence)
    collapse, appendix = collapse_rows(run, gammas, confidence), appendix_tables(run, gammas)
    leader, leader_missing = leader_rows(run, confidence)
    # the reward-ordering claim's subsection: IQM and probability of improvement per gamma (Agarwal et al. 2021)
    iqm_rows = iqm_table_rows(iqm_table(run, gammas, mode="sample", reference=1.0, confidence=confidence))
    for row in claim_rows:
        if row["id"] == "gamma-ordering-reward" and any(r["seeds"] != "0" for r in iqm_rows):
            row["tables"].append({
                "title": "IQM and probability of improvement",
                "caption": (f"Per gamma, the interquartile mean (IQM) of the seeds' evaluation scores (sample mode) "
                            f"with its {pct(confidence)} BCa interval, and the probability of improvement "
                            "P(X_gamma > X_other) of a seed of this gamma over one of gamma = 1 and over one of the "
                            "next higher gamma (Mann-Whitney U / (n m), ties half, BCa interval). The last row pools "
                            "every gamma's seeds, resampled within each gamma."),
                "header": ["gamma", "seeds", "IQM", "P(better than gamma = 1)", "next higher gamma", "P(better than it)"],
                "rows": [[r["gamma"], r["seeds"], r["iqm"], r["vs_reference"], r["adjacent"], r["vs_adjacent"]]
                         for r in iqm_rows]})

    figs, figures_missing = figure_rows(figures_dir, paper_dir)
    sensitivity = sensitivity_context(Path(data_dir), figs)
    figs, further_figures, leader_figure = place_figures(
        claim_rows, [f for f in figs if f["name"] != "sensitivity"], sensitivity)  # sensitivity: its own section
    baselines = baseline_rows(run, confidence)

    rules = [{"kind": k, "threshold": t, "rule": r} for k, t, r in RULES]
    rules.append({"kind": "representative seed", "threshold": "lower median",
                  "rule": f"Figures 4 and 5 show one seed per gamma: {REPRESENTATIVE_RULE}"})
    rules.append({"kind": "episodes to solve", "threshold": "unsolved = censored",
                  "rule": "Gym's episodes before solve (summary.json solved_gym); an unsolved or diverged seed "
                          "(parameters became non-finite; a result, counted as not solved) is right-censored: "
                          "it ranks after every solved seed and no number stands in for it, so medians, their "
                          "exact CIs and every test are the same whatever the budget placeholder"})
    rules.append({"kind": "collapse", "threshold": f"{COLLAPSE_STEPS:g} steps",
                  "rule": f"a seed whose final policy (evaluation mean, sample mode) lasts under {COLLAPSE_STEPS:g} "
                          f"steps: collapsed if its trailing {GYM_WINDOW}-episode mean once exceeded "
                          f"{NEVER_BALANCES_MAX_MEAN:g} steps, never learned otherwise"})

    alpha = 1.0 - confidence
    seeds_note = (
        "Seeds per gamma are params (train.seeds, train.gamma1_seeds); the data have "
        + ", ".join(f"{r['seeds']} at gamma {r['gamma']}" for r in sweep_train if r["seeds"] != Label.NOT_RUN)
        + f". Why: a single published run is judged by its rank among ours, and a two-sided distribution-free "
        f"rank test at alpha {alpha:g} can reject only with n >= {min_rank_n(alpha)} runs (2 / (n + 1) <= alpha), "
        f"hence {params.train.gamma1_seeds} seeds at gamma = 1, whose run the paper reports in most detail. "
        f"At {len(params.train.seeds)} seeds a Clopper-Pearson interval of a share is at most "
        f"{_max_cp_width(len(params.train.seeds), confidence):.2f} wide (at a share of one half), narrow enough for "
        f"the yes/no outcomes and the paired gamma comparisons that are not borderline; the claims that stay "
        f"undetermined say how many seeds would decide."
    )

    choices = choice_rows(params, run)
    prov = provenance(run, Path(params_path) if params_path is not None else None, repo_dir)
    seed_files = {"md": SEEDS_NAME + ".md", "tex": SEEDS_NAME + ".tex"}
    return {
        "paper": pub.paper,
        "scope": scope_text(run, sweep_train, baselines, leader, sensitivity, len(claim_rows)),
        "limitations": limitation_items(claim_rows, alpha, leader, prov, sensitivity),
        "baselines": baselines,
        "further_figures": further_figures,
        "leader_figure": leader_figure,
        "leader_figure_ref": next((f for f in figs if f["name"] == "algorithms"), None),  # drawn here or at a claim
        "seed_files": seed_files,
        "seed_rows": str(sum(len(t["rows"]) for t in appendix)),
        "data_dir": str(data_dir),
        "confidence": pct(confidence),
        "alpha": f"{1.0 - confidence:.3g}",
        "undetermined": Label.UNDETERMINED.value,
        "counts": counts,
        "counts_text": ", ".join(f"{n} {k}" for k, n in counts.items() if n or k != Label.NOT_TESTED),
        "multiplicity": multiplicity,
        "partial": partial_text(missing, untested),
        "partial_tex": RawLatex(latex_escape(partial_text(missing, untested)).replace("--", "-{}-")),  # no en dash
        "n_claims": len(claim_rows),
        "n_tested": len(tested),
        "tests_text": ", ".join(f"{n} {k}" for k, n in tests_counts.items() if n),
        "kinds": [{"kind": k, "meaning": m, "claims": str(kinds_count[k]), "tested": "yes" if k in TESTABLE else "no"}
                  for k, m in CLAIM_KINDS.items()],
        "collapse": collapse,
        "leader": leader,
        "leader_missing": leader_missing,
        "appendix": appendix,
        "seeds_note": seeds_note,
        "stability": stability.stability_rows(pub.claims, found),
        "stability_note": stability.stability_note(found, fresh_text, params.report.stability_resamples,
                                                   params.report.stability_seed),
        "registration": stability.registration_rows(pub.claims, found),
        "headline": headline,
        "claims": claim_rows,
        "sweep_train": sweep_train,
        "sweep_eval": sweep_eval,
        "choices": choices,
        "choice_blocks": [{"block": b, "rows": [r for r in choices if r["block"] == b]}
                          for b in dict.fromkeys(r["block"] for r in choices)],
        "rules": rules,
        "errata": load_errata(errata_path),
        "provenance": prov,
        "figures": figs,
        "figures_missing": figures_missing,
        "sensitivity": sensitivity,
        "window": params.figures.window,
        # the task's numbers, from cartpole.py (published.yaml's constants state the same)
        "task": {"episode_cap": MAX_STEPS, "gym_threshold": SOLVE_THRESHOLD, "gym_trials": GYM_WINDOW},
    }


# =========================================================================================
# Rendering
# =========================================================================================

_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
    "<": r"\textless{}", ">": r"\textgreater{}", "|": r"\textbar{}",
}
_LATEX_UNICODE = {
    "±": r"\ensuremath{\pm}", "γ": r"\ensuremath{\gamma}", "ρ": r"\ensuremath{\rho}",
    "α": r"\ensuremath{\alpha}", "θ": r"\ensuremath{\theta}", "≤": r"\ensuremath{\leq}",
    "≥": r"\ensuremath{\geq}", "∞": r"\ensuremath{\infty}", "×": r"\ensuremath{\times}",
    "−": "-", "–": "--", "—": "---", "…": r"\ldots{}", "‘": "`", "’": "'", "“": "``", "”": "''",
    "°": r"\ensuremath{^\circ}", "\u00a0": "~",
}


def latex_escape(value: Any) -> str:
    """LaTeX for a plain string: special characters escaped, Unicode spelled in ASCII LaTeX, and
    `code` spans (the Markdown the shared strings carry) set in \\texttt."""
    if isinstance(value, RawLatex):
        return value
    parts = re.split(r"`([^`\n]+)`", str(value))
    return RawLatex("".join(_escape_chars(p) if i % 2 == 0 else r"\texttt{" + _escape_chars(p) + "}"
                            for i, p in enumerate(parts)))


def _escape_chars(text: str) -> str:
    out = []
    for ch in text:
        if ch in _LATEX_SPECIAL:
            out.append(_LATEX_SPECIAL[ch])
        elif ch in _LATEX_UNICODE:
            out.append(_LATEX_UNICODE[ch])
        elif ord(ch) < 128:
            out.append(ch)
        else:
            plain = unicodedata.normalize("NFKD", ch).encode("ascii", "ignore").decode()
            out.append(_escape_chars(plain) if plain else "?")
    return "".join(out)


def md_cell(value: Any) -> str:
    """A GitHub pipe-table cell: no pipes, no line breaks."""
    return " ".join(str(value).split()).replace("|", "\\|")


def _environments(templates_dir: Path):
    import jinja2

    loader = jinja2.FileSystemLoader(str(templates_dir))
    md = jinja2.Environment(loader=loader, undefined=jinja2.StrictUndefined, autoescape=False,
                            trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)
    md.filters["cell"] = md_cell
    tex = jinja2.Environment(
        loader=loader, undefined=jinja2.StrictUndefined, autoescape=False,
        block_start_string=r"\BLOCK{", block_end_string="}",
        variable_start_string=r"\VAR{", variable_end_string="}",
        comment_start_string=r"\#{", comment_end_string="}",
        line_statement_prefix="%%", line_comment_prefix="%#",
        trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True,
        finalize=latex_escape,  # every \VAR{} is escaped; RawLatex passes through
    )
    tex.filters["latex"] = latex_escape
    tex.filters["raw"] = RawLatex
    return md, tex


def render_report(
    data_dir: Path | str = Path("data"),
    paper_dir: Path | str = Path("paper"),
    params_path: Path | str | None = None,
    reference_timing: Path | str | None = None,
    published: Path | str | None = None,
    *,
    gammas: Sequence[float] | None = None,
    allow_partial: bool = False,
) -> list[Path]:
    """Write <paper_dir>/report.md and <paper_dir>/report.tex, and the per-seed tables
    <paper_dir>/seeds.md and seeds.tex, from <paper_dir>/templates/ (TEMPLATES),
    with the published numbers of `published` (default: params report.published), the
    figures of <paper_dir>/figures/ and the reference loop's timing `reference_timing`
    (default: params report.reference_timing), and paper/metrics/ (write_metrics). Returns
    the paths written: the two reports first, then the per-seed files, then the metrics.

    gammas: report on these (default: train.gammas). An input the report needs that is
    absent (`report_inputs`: what params, or `gammas`, call for) is a BadInput naming it,
    and nothing is written; with allow_partial the report is written from the data present.
    Either way a claim without data (its gamma absent, or not among those reported on) is
    marked not tested, and the top of the report says so."""
    paper_dir = Path(paper_dir)
    templates = paper_dir / "templates"
    for name in TEMPLATES:
        if not (templates / f"{name}.j2").is_file():
            raise BadInput(f"{templates / name}.j2: report template not found")
    if not Path(data_dir).is_dir():
        raise BadInput(f"{data_dir}: data directory not found")
    params = load_params(params_path)
    timing = reference_timing if reference_timing is not None else params.report.reference_timing
    wanted = [float(g) for g in (gammas if gammas is not None else params.train.gammas)]
    missing = report_inputs(data_dir, paper_dir, params, wanted, timing)
    writes = f"a partial report (claims without data marked {Label.NOT_TESTED})"
    if not allow_partial:
        refuse_partial("report", missing, writes)
    ctx = build_context(data_dir, params, published if published is not None else params.report.published,
                        paper_dir / "figures",
                        params_path=params_path, paper_dir=paper_dir,
                        reference_timing=timing, gammas=gammas, missing=missing)
    md_env, tex_env = _environments(templates)
    texts = {name: (md_env if name.endswith(".md") else tex_env).get_template(f"{name}.j2").render(**ctx)
             for name in TEMPLATES}
    return [*(write_text_atomic(paper_dir / name, text) for name, text in texts.items()),
            *write_metrics(RunData(Path(data_dir), wanted), ctx["counts"], paper_dir / METRICS_DIR)]


SEEDS_NAME = "seeds"
"""paper/seeds.md and paper/seeds.tex: the per-seed tables (the report's appendix points there)."""
TEMPLATES = ("report.md", "report.tex", f"{SEEDS_NAME}.md", f"{SEEDS_NAME}.tex")
"""What render_report writes into paper_dir, each from templates/<name>.j2, in this order."""


METRICS_DIR = "metrics"
"""paper/metrics/: what `dvc metrics show` lists (dvc.yaml's report stage declares it)."""


def write_metrics(run: RunData, counts: dict[str, int], out: Path) -> list[Path]:
    """out/gamma-G.json per gamma with a training run (rundata.run_metrics: solved share,
    median episodes before solve, evaluation mean) and out/tally.json, the report's count
    of each verdict word that some claim got (a word no claim got is left out, so the
    table stays within 120 columns)."""
    written = []
    for g in run.gammas():
        if run.summary(g) is not None:
            written.append(write_json_atomic(out / f"{gamma_dirname(g)}.json",
                                                     run_metrics(run.summary(g), run.evaluation(g))))
    tally = {Label(word).name.lower(): n for word, n in counts.items() if n}
    written.append(write_json_atomic(out / "tally.json", tally))
    return written
