"""The report's tables, as pre-formatted strings for the templates: the gamma sweep's
training and evaluation, the choices params.yaml made, the figures' manifest and where each
figure is drawn, collapse, the per-seed appendix, the Section 4.2 leader runs and the
baselines (report.build_context puts them into its context)."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from pydantic import BaseModel

from cpreplicate.dataio import formats
from cpreplicate.analysis.claims import Subject
from cpreplicate.analysis.gather import gather_censored, leader_run
from cpreplicate.analysis.prose import fmt, fmt_ci
from cpreplicate.analysis.seeds import fate_shares, seed_rows
from cpreplicate.dataio.config import (
    BaselineParams,
    EvaluateParams,
    FiguresParams,
    Params,
    ReportParams,
    TrainParams,
)
from cpreplicate.errors import BadInput
from cpreplicate.dataio.formats import Label
from cpreplicate.dataio.rundata import DIRS as LEADER_DIRS
from cpreplicate.dataio.rundata import (
    RunData,
    budget,
    diverged_seeds,
    eval_across,
    eval_seed_means,
    median_to_solve,
    representative_seed,
    solve_episodes,
    solved_map,
)
from cpreplicate.analysis.stats import bootstrap_ci, iqm, iqm_ci, median_ci, proportion_ci


class RawLatex(str):
    """A string the LaTeX template must not escape (already LaTeX)."""


def _g(g: float) -> str:
    return repr(float(g))


def _stat_text(values: Sequence[float], confidence: float) -> str:
    m = float(np.mean(values))
    lo, hi = bootstrap_ci(values, "mean", confidence)
    return f"{fmt(m)} {fmt_ci((lo, hi))} (n = {len(values)})"


def sweep_rows(run: RunData, gammas: Sequence[float], confidence: float) -> tuple[list[dict], list[dict]]:
    train_rows, eval_rows = [], []
    for g in gammas:
        summary = run.summary(g)
        if summary is None:
            train_rows.append({"gamma": _g(g), "seeds": Label.NOT_RUN, "solved": Label.NOT_RUN, "diverged": Label.NOT_RUN,
                               "median": Label.NOT_RUN, "iqm": Label.NOT_RUN, "ci": Label.NOT_RUN, "rep_seed": Label.NOT_RUN,
                               "budget": Label.NOT_RUN})
        else:
            vals = solve_episodes(summary)
            b = budget(summary)
            sm = solved_map(summary)
            n = len(vals)
            k = sum(v is not None for v in sm.values())
            arr = list(vals.values())  # +inf: unsolved (or diverged) within the budget

            def show(x: float) -> str:
                return "unsolved" if math.isinf(x) else fmt(x, 1)

            med = median_to_solve(summary)  # unsolved ranked last: the metrics' median_ep too
            lo, hi = median_ci(arr, confidence)
            q = iqm(arr) if n else math.nan
            klo, khi = proportion_ci(k, n, confidence)
            by_seed: dict[int | str, int | float | None] = {s: at for s, at in sm.items()}
            train_rows.append({"gamma": _g(g), "seeds": str(n), "budget": f"{b:g}",
                               "solved": f"{k}/{n} ({k / n:.0%}) [{klo:.2f}, {khi:.2f}]",
                               "diverged": f"{len(diverged_seeds(summary))}/{n}",
                               "median": show(med), "iqm": "unsolved in the middle half" if math.isinf(q) else fmt(q, 1),
                               "ci": "n/a (too few seeds)" if lo == -math.inf else f"[{show(lo)}, {show(hi)}]",
                               "rep_seed": str(representative_seed(by_seed, list(vals)))})
        ev = run.evaluation(g)
        erow = {"gamma": _g(g), "trials": Label.NOT_RUN if ev is None else str(ev.trials)}
        for mode in formats.EVAL_MODES:
            acr = eval_across(ev, mode)
            if acr is not None:  # BCa, from the per-seed means (the eval file's ci95 is a percentile one)
                means = eval_seed_means(ev, mode)
                q, q_lo, q_hi = iqm_ci(means, confidence)
                erow[mode] = (f"{fmt(acr.mean)} {fmt_ci(bootstrap_ci(means, 'mean', confidence, method='BCa'))}; "
                              f"median {fmt(acr.median)}, IQM {fmt(q)} {fmt_ci((q_lo, q_hi))} (n = {acr.n})")
            else:
                erow[mode] = Label.NOT_RUN
        eval_rows.append(erow)
    return train_rows, eval_rows


def field_docs(model: type[BaseModel]) -> dict[str, str]:
    """Each field's docstring (pydantic's `use_attribute_docstrings` makes it the field's
    description), on one line: the text `--help` shows too."""
    return {name: " ".join((f.description or "").split()) for name, f in model.model_fields.items()}


def _show_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return ", ".join(_show_value(x) for x in v)
    if isinstance(v, float):
        return repr(v)
    return str(v)


BLOCKS: tuple[tuple[str, type[BaseModel]], ...] = (
    ("baseline", BaselineParams),
    ("train", TrainParams),
    ("evaluate", EvaluateParams),
    ("figures", FiguresParams),
    ("report", ReportParams),
)


def choice_rows(params: Params, run: RunData | None = None) -> list[dict]:
    """One row per params key: value used and the field's docstring. For the train block a
    value that differs from what summary.json says the data were trained with is flagged."""
    used: dict[str, set[str]] = {}
    if run is not None:
        for g in run.gammas():
            summary = run.summary(g)
            for k, v in (summary.params if summary is not None else {}).items():
                used.setdefault(k, set()).add(_show_value(v))
    rows = []
    for block, model in BLOCKS:
        docs = field_docs(model)
        values = getattr(params, block)
        for name in model.model_fields:
            val = _show_value(getattr(values, name))
            if block == "train" and name in used and used[name] != {val}:
                val += f" (the data: {'; '.join(sorted(used[name]))})"
            rows.append({"block": block, "key": name, "value": val, "doc": docs.get(name, "")})
    return rows


def leader_arithmetic(run: RunData) -> str:
    """What the leader stage's runs computed with (their summaries' `arithmetic`), and what
    that means for reproducing them elsewhere."""
    kinds = set()
    for cfg in LEADER_DIRS:
        lr = leader_run(run, cfg)
        if lr is not None:
            kinds.add("pinned" if lr.summary.arithmetic else "native")
    if not kinds:
        return "the leader stage was not run"
    if kinds == {"pinned"}:
        return ("pinned (ATEN_CPU_CAPABILITY=default, MKL_CBWR=COMPATIBLE): the leader outputs are the same on "
                "every x86-64 CPU")
    return ("native (this CPU's torch kernels, leader.arithmetic): data/leader/ (the SB3 and reference-loop curves, "
            "evaluations and wall times), the algorithms figure and the Section 4.2 rows are reproducible on CPUs of "
            "the same vector instruction sets only; leader.arithmetic: pinned makes them CPU-independent at about "
            "twice the stage's time")


def figure_rows(figures_dir: Path, paper_dir: Path) -> tuple[list[dict], str]:
    """The figures of <figures_dir>/manifest.json (written by the figures stage) with paths
    relative to paper_dir, and a sentence on what is not rendered ("" if nothing)."""
    manifest_path = figures_dir / formats.MANIFEST_NAME
    if not manifest_path.is_file():
        return [], f"No figures: {manifest_path} not found (run `cpreplicate figures`)."
    manifest = formats.load(formats.FigureManifest, manifest_path)
    rel = Path(os.path.relpath(figures_dir, paper_dir)).as_posix()
    rows = []
    for f in manifest.figures:
        for name in (f.png, f.pdf):
            if not (figures_dir / name).is_file():
                raise BadInput(f"{manifest_path}: lists {name}, but {figures_dir / name} does not exist")
        rows.append({"name": f.name, "title": f.title, "caption": f.caption, "png": f"{rel}/{f.png}",
                     "pdf": f"{rel}/{f.pdf}", "tex_width": RawLatex(f"{f.width_fraction:.2f}\\textwidth")})
    missing = "; ".join(f"{m.name} ({m.reason})" for m in manifest.not_rendered)
    return rows, f"Not rendered: {missing}." if missing else ""


def _max_cp_width(n: int, confidence: float) -> float:
    lo, hi = proportion_ci(n // 2, n, confidence)
    return hi - lo


def collapse_rows(run: RunData, gammas: Sequence[float], confidence: float) -> list[dict]:
    """Per gamma: seeds whose final policy lasts under COLLAPSE_STEPS steps, split into those
    that balanced earlier (collapsed) and those that never did, each with its CP interval."""
    rows = []
    for g in gammas:
        seeds = seed_rows(run, g)
        shares = fate_shares(seeds, confidence)
        k_c, n, ci_c = shares["collapsed"]
        k_n, _, ci_n = shares["never learned"]
        if not n:
            rows.append({"gamma": _g(g), "evaluated": Label.NOT_RUN, "collapsed": Label.NOT_RUN, "never": Label.NOT_RUN, "seeds": ""})
            continue
        rows.append({"gamma": _g(g), "evaluated": str(n),
                     "collapsed": f"{k_c}/{n} [{ci_c[0]:.2f}, {ci_c[1]:.2f}]",
                     "never": f"{k_n}/{n} [{ci_n[0]:.2f}, {ci_n[1]:.2f}]",
                     "seeds": ", ".join(str(r.seed) for r in seeds if r.fate == "collapsed") or "none"})
    return rows


def appendix_tables(run: RunData, gammas: Sequence[float]) -> list[dict]:
    """Per gamma, one row per seed: what it did in training and how its final policy evaluates."""
    out = []
    for g in gammas:
        rows = seed_rows(run, g)
        if not rows:
            continue

        def opt(x: float | None, digits: int = 2) -> str:
            return "not evaluated" if x is None else fmt(x, digits)

        out.append({"gamma": _g(g), "rows": [
            {"seed": str(r.seed), "episodes": str(r.episodes),
             "solved": "unsolved" if r.solved_gym is None else str(r.solved_gym),
             "first_perfect": "none" if r.first_perfect is None else str(r.first_perfect),
             "max_trailing": fmt(r.max_trailing, 1), "sample": opt(r.final_sample), "greedy": opt(r.final_greedy),
             "stopped": r.stopped, "fate": r.fate} for r in rows]})
    return out


def leader_rows(run: RunData, confidence: float) -> tuple[list[dict], str]:
    """Section 4.2's algorithms on this machine (data/leader/, the leader stage): per
    configuration its runs to Gym's rule, censored runs ranked last, and a sentence when the
    stage did not run. Every configuration directory is read, so the report vouches for it."""
    root = run.root / "leader"
    if not root.is_dir():
        return [], f"The leader stage was not run ({root} not found): the Section 4.2 claims say not run."
    rows = []
    for cfg in LEADER_DIRS:
        lr = leader_run(run, cfg)
        if lr is None:
            continue
        seeds = lr.summary.seeds  # seed (decimal string) -> its outcome
        subject = Subject(source="leader", config=cfg)
        ep, _ = gather_censored(run, subject, "episodes")
        assert ep is not None  # its directory is present (leader_run above)
        secs = gather_censored(run, subject, "seconds")[0] if lr.timing else None
        k, n = ep.solved, ep.n
        klo, khi = proportion_ci(k, n, confidence)
        steps = sum(v.env_steps for v in seeds.values())
        total = sum(t.train_seconds for t in lr.timing.per_seed.values()) if lr.timing else None
        greedy = eval_across(lr.evaluation, "greedy")
        rows.append({
            "config": cfg, "algorithm": lr.summary.algorithm, "runs": str(n), "k": k, "n": n,
            "budget": f"{lr.summary.budget:,} {lr.summary.budget_unit}",
            "solved": f"{k}/{n} [{klo:.2f}, {khi:.2f}]",
            "episodes": ep.median_text(confidence).removeprefix("median "),
            "seconds": Label.NOT_RUN if secs is None else secs.median_text(confidence).removeprefix("median "),
            "per_step": Label.NOT_RUN if not total or not steps else f"{total / steps * 1e3:.3f}",
            "greedy": Label.NOT_RUN if greedy is None else f"{fmt(greedy.mean)} {fmt_ci(greedy.ci95)} (n = {greedy.n})",
        })
    return rows, ""


CONTROLLERS = {
    "paper": "the paper's physics baseline: one-step lookahead, the push that minimises the pole's next angular velocity",
    "pole-and-cart": "one-step lookahead on a cost of both the pole's and the cart's next velocities",
    "lqr": "a linear-quadratic regulator about upright rest, its force snapped to the nearer allowed push",
}
"""What each baseline controller is (cpreplicate/controllers.py), for the baselines table."""


def baseline_rows(run: RunData, confidence: float) -> list[dict]:
    """One row per baseline controller with data: its trials, mean return with the bootstrap
    CI of the mean, spread, range, share of perfect (200-step) trials."""
    rows = []
    known = list(CONTROLLERS)  # the paper's baseline first
    for name in sorted(run.controllers(), key=lambda n: (known.index(n) if n in known else len(known), n)):
        b = run.baseline(name)
        if b is None or b.metrics is None:
            continue
        m = b.metrics
        ci = bootstrap_ci(list(b.returns), "mean", confidence) if b.returns is not None and len(b.returns) > 1 else None
        rows.append({"controller": name, "what": CONTROLLERS.get(name, name), "trials": str(m.trials),
                     "mean": f"{fmt(m.mean)} ± {fmt(m.std)}" + (f" {fmt_ci(ci)}" if ci is not None else ""),
                     "range": f"{fmt(m.min, 0)} to {fmt(m.max, 0)}", "perfect": f"{m.perfect_fraction:.0%}",
                     "solved": "yes" if m.solved else "no"})
    return rows


def place_figures(claim_rows: list[dict], figs: list[dict], sensitivity: dict) -> tuple[list[dict], list[dict], dict | None]:
    """Number the figures in the order the report draws them: each at the first claim whose
    `figures` names it (later claims refer to it), then the sensitivity study's, then the
    Section 4.2 algorithms figure if no claim drew it, then the rest ("further figures", where
    a figure no claim names goes). Sets each claim row's "figures" (drawn there) and
    "figure_refs" (drawn earlier); returns (all figures in order, further figures, the
    leader section's figure or None)."""
    by_name = {f["name"]: f for f in figs}
    order: list[dict] = []

    def place(f: dict) -> dict:
        f["number"] = str(len(order) + 1)
        f["label"] = RawLatex("fig:" + re.sub(r"[^A-Za-z0-9-]", "-", f["name"]))
        order.append(f)
        return f

    for row in claim_rows:
        row["figures"], row["figure_refs"] = [], []
        for name in row.pop("figure_names"):
            f = by_name.get(name)
            if f is None:
                continue  # not rendered: the figures' manifest says so
            if "number" in f:
                if f not in row["figures"] and f not in row["figure_refs"]:
                    row["figure_refs"].append(f)
            else:
                row["figures"].append(place(f))
    if sensitivity.get("figure") is not None:
        place(sensitivity["figure"])
    leader_fig = by_name.get("algorithms")
    leader_fig = place(leader_fig) if leader_fig is not None and "number" not in leader_fig else None
    further = [place(f) for f in figs if "number" not in f]
    return order, further, leader_fig
