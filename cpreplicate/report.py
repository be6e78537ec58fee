"""The replication report: paper/report.md and paper/report.tex from one shared context, and
the per-seed tables it points to, paper/seeds.md and paper/seeds.tex.

The report has the shape of a ReScience C / ML Reproducibility Challenge paper: a summary
(scope, each claim in a plain sentence with its verdict, what the sensitivity study says
explains the differences), the claims with their kinds, the method, one subsection per claim
(published, ours, verdict, what the check could detect, its figures: published.yaml's
`figures`, each drawn at the first claim naming it; a claim row's `tables` holds any further
table of its subsection), what goes beyond the paper, the limitations and the appendices.

`build_context` reads the data tree (through cpreplicate.rundata; formats:
docs/formats.md), the published numbers (params report.published: paper/published.yaml), the
params and the figures stage's manifest (paper/figures/manifest.json), decides every claim's
verdict with cpreplicate.analysis (claims.decide on the data tree's evidence), and returns
plain, pre-formatted strings; the two Jinja2 templates in
paper/templates/ only lay them out. No published number is written here. The report does
not import cpreplicate.figures (nor matplotlib): what the figures are is the manifest's.
"""

from __future__ import annotations

import hashlib
import math
import importlib.metadata
import os
import platform
import re
import subprocess
import unicodedata
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml

from cpreplicate import formats
from cpreplicate.analysis import claims, stability, study
from cpreplicate.analysis.claims import Subject
from cpreplicate.analysis.gather import RunEvidence, gather_censored, leader_run
from cpreplicate.analysis.loading import load_published, load_reference_timing
from cpreplicate.analysis.prose import fmt, fmt_ci, fmt_p, pct
from cpreplicate.analysis.seeds import fate_shares, iqm_table, iqm_table_rows, seed_rows
from cpreplicate.analysis.verdict import (
    CLAIM_KINDS,
    COLLAPSE_STEPS,
    HARDWARE_FACTOR,
    LABELS,
    NEVER_BALANCES_MAX_MEAN,
    RULES,
    TESTABLE,
)
from cpreplicate.cartpole import GYM_WINDOW, MAX_STEPS, SOLVE_THRESHOLD
from cpreplicate.config import (
    BaselineParams,
    EvaluateParams,
    FiguresParams,
    Params,
    ReportParams,
    TrainParams,
    gamma_dirname,
    load_params,
)
from cpreplicate.errors import BadInput
from cpreplicate.files import write_json_atomic, write_text_atomic
from cpreplicate.formats import Label
from cpreplicate.leaderdata import DIRS as LEADER_DIRS
from cpreplicate.leaderdata import expected_configs
from cpreplicate.rundata import (
    REPRESENTATIVE_RULE,
    MissingInput,
    RunData,
    diverged_seeds,
    budget,
    eval_across,
    eval_seed_means,
    missing_inputs,
    refuse_partial,
    median_to_solve,
    representative_seed,
    run_metrics,
    seeds_of,
    solve_episodes,
    solved_map,
)
from cpreplicate.stats import bootstrap_ci, holm, iqm, iqm_ci, median_ci, min_rank_n, proportion_ci

# =========================================================================================
# Context pieces
# =========================================================================================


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
            train_rows.append({"gamma": _g(g), "seeds": str(n), "budget": f"{b:g}",
                               "solved": f"{k}/{n} ({k / n:.0%}) [{klo:.2f}, {khi:.2f}]",
                               "diverged": f"{len(diverged_seeds(summary))}/{n}",
                               "median": show(med), "iqm": "unsolved in the middle half" if math.isinf(q) else fmt(q, 1),
                               "ci": "n/a (too few seeds)" if lo == -math.inf else f"[{show(lo)}, {show(hi)}]",
                               "rep_seed": str(representative_seed(sm, list(vals)))})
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


def field_docs(model: type) -> dict[str, str]:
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


BLOCKS: tuple[tuple[str, type], ...] = (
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


def load_errata(path: Path) -> list[dict] | None:
    if not path.is_file():
        return None
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise BadInput(f"{path}: not valid YAML ({exc.__class__.__name__})") from exc
    if isinstance(raw, dict) and "errata" in raw:
        raw = raw["errata"]
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise BadInput(f"{path}: expected a list of entries with where, printed, corrected, why")
    out = []
    for i, e in enumerate(raw):
        if not isinstance(e, dict):
            raise BadInput(f"{path}: entry {i} is not a mapping")
        missing = [k for k in ("where", "printed", "corrected", "why") if k not in e]
        if missing:
            raise BadInput(f"{path}: entry {i} lacks {', '.join(missing)}")
        out.append({k: " ".join(str(e[k]).split()) for k in ("where", "printed", "corrected", "why")})
    return out


CODE_PATHS = ("cpreplicate", "params.yaml", "dvc.yaml")
"""What produces the results: a change here that is not committed means the report's
numbers may not come from the commit it names."""


def _git(args: Sequence[str], cwd: Path) -> str | None:
    """git's stdout, or None when git is missing, fails or this is not a checkout."""
    try:
        r = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout if r.returncode == 0 else None


def code_state(repo_dir: Path | str | None = None) -> dict:
    """The commit of the code that produced the results, and whether the working tree has
    uncommitted changes under CODE_PATHS, at report time.

    The commit is the last one that changed CODE_PATHS (not HEAD): committing the report
    and dvc.lock afterwards does not change it, so `dvc repro` on a clean checkout writes
    the committed report again byte for byte. Without git: "unknown"."""
    cwd = Path(repo_dir) if repo_dir is not None else Path.cwd()
    top = _git(["rev-parse", "--show-toplevel"], cwd)
    log = _git(["log", "-1", "--format=%H", "--", *CODE_PATHS], Path(top.strip())) if top else None
    status = _git(["status", "--porcelain", "--untracked-files=all", "--", *CODE_PATHS], Path(top.strip())) if top else None
    commit = log.strip() if log and re.fullmatch(r"[0-9a-f]{40}", log.strip()) else None
    paths = "cpreplicate/, params.yaml, dvc.yaml"
    if commit is None or status is None:
        return {"commit": "unknown", "dirty": None, "changed": [], "warning": "",
                "note": f"unknown: no git, or no commit changing {paths}"}
    changed = sorted({line[3:].strip() for line in status.splitlines() if line.strip()})
    if not changed:
        return {"commit": commit, "dirty": False, "changed": [], "warning": "",
                "note": f"the last commit changing {paths}; no uncommitted changes there"}
    shown = ", ".join(changed[:5]) + (f" and {len(changed) - 5} more" if len(changed) > 5 else "")
    return {"commit": commit, "dirty": True, "changed": changed,
            "warning": f"dirty: results may not match commit {commit}",
            "note": f"the last commit changing {paths}; dirty: results may not match it, uncommitted changes: {shown}"}


_LIBS = ("cpreplicate", "torch", "numpy", "gymnasium", "matplotlib", "jinja2", "pyyaml", "pydantic")


def provenance(run: RunData, params_path: Path | None, repo_dir: Path | str | None = None) -> dict:
    data_versions: dict[str, set[str]] = {}
    threads: set[str] = set()
    backends: set[str] = set()
    for g in run.gammas():
        s = run.summary(g)
        if s is None:
            continue
        for k, v in s.versions.items():
            data_versions.setdefault(str(k), set()).add(str(v))
        threads.add(str(s.threads))
        backends.add(str(s.params.get("backend", "torch")))
    names = list(_LIBS) + sorted(set(data_versions) - set(_LIBS))
    versions = []
    for n in names:
        try:
            installed = importlib.metadata.version(n)
        except importlib.metadata.PackageNotFoundError:
            installed = "n/a"
        versions.append({"name": n, "data": ", ".join(sorted(data_versions.get(n, ()))) or "n/a",
                         "installed": installed})
    if params_path is not None and Path(params_path).is_file():
        sha = hashlib.sha256(Path(params_path).read_bytes()).hexdigest()
        params_file = str(params_path)
    else:
        sha = "absent (all defaults)"
        params_file = str(params_path) if params_path is not None else "not given"
    code = code_state(repo_dir)
    return {
        "commit": code["commit"],
        "code_note": code["note"],
        "dirty": code["warning"],
        "params_file": params_file,
        "params_sha256": sha,
        "versions": versions,
        "threads": ", ".join(sorted(threads)) or "unknown",
        "backend": ", ".join(sorted(backends)) or "unknown",
        "arithmetic": ("bit-identical on every CPU (docs/arithmetic.md)" if backends == {"compiled"}
                       else "reproducible only on the CPU that made it" if backends else "unknown"),
        "fingerprint": hashlib.sha256(formats.FINGERPRINTS.read_bytes()).hexdigest()[:16],
        "leader_arithmetic": leader_arithmetic(run),
        "machine": f"{platform.system()} {platform.release()} {platform.machine()}, {os.cpu_count()} CPUs",
        "python": platform.python_version(),
    }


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
        seeds = seeds_of(lr.summary)
        subject = Subject(source="leader", config=cfg)
        ep, _ = gather_censored(run, subject, "episodes")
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
# The sensitivity study (optional: data/sensitivity/scores.json)
# =========================================================================================

# Short verdict labels, so a cell x claim table fits the page; the report prints the key.
VERDICT_ABBREV = {Label.CONFIRMED: "CF", Label.CONSISTENT: "CS", Label.CONTRADICTED: "X", Label.UNDETERMINED: "U",
                  Label.UNTESTABLE: "UT", Label.NOT_TESTED: "-"}
assert set(VERDICT_ABBREV) == set(LABELS)


def _score(x: float | None, ci: Sequence[float] | None) -> str:
    return "n/a" if x is None else f"{x:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"


def sensitivity_context(data_dir: Path, figures: Sequence[dict]) -> dict:
    """What the section "Which choices explain the paper" shows, from scores.json (written by
    the sensitivity study, cpreplicate.analysis.study); `ran` False with a sentence when it is absent."""
    path = Path(data_dir) / formats.SENSITIVITY_DIR / formats.SCORES_NAME
    figure = next((f for f in figures if f["name"] == "sensitivity"), None)
    if not path.is_file():
        return {"ran": False, "missing": f"The sensitivity study was not run ({path} not found).", "figure": None}
    scores = formats.load(formats.SensitivityScores, path).model_dump(mode="json")
    ranked = study.ranked(scores)
    top = [{"cell": c["name"], "describe": c["describe"], "rule": r["rule"],
            "gamma1": _score(r["gamma1_score"], r["gamma1_ci"]), "top_share": f"{r['top_share']:.0%}",
            "full": _score(r["full_score"], r["full_ci"]),
            "km": "n/a" if r["km_cdf"] is None else f"{r['km_cdf']:.2f}",
            "verdicts": [VERDICT_ABBREV[v["verdict"]] for v in r["verdicts"]]} for c, r in ranked]
    per_rule = [{"cell": c["name"], "scores": [f"{r['gamma1_score']:.2f}" for r in c["rules"]]} for c in scores["cells"]]
    holds = [{"claim": h["claim"], "text": (f"holds under every rule, in all {h['cells_run']} cells where it was run"
                                              if h["everywhere"] else
                                              f"holds in every cell where run under {', '.join(h['rules'])} only"
                                              if h["rules"] else "under no rule does it hold in every cell")}
             for h in scores["holds"]]
    grouped: dict[tuple[str, str, str, str, str], list[str]] = {}  # one line per change, its rules listed
    for h in scores["hinges"]:
        key = (h["claim"], h["cell"], h["choice"], h["default_verdict"], h["cell_verdict"])
        grouped.setdefault(key, []).append(h["rule"])
    hinges = [f"{claim}: {dv} under {scores['default']}, {cv} under {cell} (changes {choice}; rules {', '.join(rules)})"
              for (claim, cell, choice, dv, cv), rules in grouped.items()]
    od = scores["ordering"]
    ordering = "; ".join(f"{k.replace('_', ' ')} in " + (", ".join(f"{e['cell']}/{e['rule']}" for e in od[k]) or "none")
                         for k in od)
    return {
        "ran": True, "missing": "", "path": str(path), "figure": figure,
        "confidence": pct(scores["confidence"]), "resamples": str(scores["resamples"]),
        "band": f"{scores['episode_band']:g}", "published_episodes": f"{scores['published_episodes']:,.0f}",
        "best": scores["best"], "default": scores["default"],
        "claims": scores["claims"], "rules": scores["rules"],
        "key": ", ".join(f"{a} {v}" for v, a in VERDICT_ABBREV.items()),
        "top": top, "per_rule": per_rule, "holds": holds, "hinges": hinges, "ordering": ordering,
        "paragraph": study.explain_paragraph(scores),
    }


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
    claim_rows, headline, verdicts = [], [], {}
    for i, c in enumerate(pub.claims, 1):
        v = verdicts[c.id] = claims.decide(c, evidence)
        ran = v.ran  # False only from verdict.not_run, whose verdict is NOT_TESTED (Verdict checks both agree)
        label = v.verdict
        printed = c.printed if c.printed is not None else c.value if c.value is not None else ""
        what = c.what if c.what is not None else c.id
        row = {"no": f"C{i}", "id": c.id, "section": c.section, "what": what,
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


class RawLatex(str):
    """A string the LaTeX template must not escape (already LaTeX)."""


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
            *write_metrics(RunData(Path(data_dir)), ctx["counts"], paper_dir / METRICS_DIR)]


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
