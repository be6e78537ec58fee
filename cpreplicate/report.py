"""The replication report: paper/report.md and paper/report.tex from one shared context.

`build_context` reads the data tree (formats: docs/formats.md), the published numbers
(paper/published.yaml), the params and the rendered figures, decides every claim's verdict
with cpreplicate.verdicts, and returns plain, pre-formatted strings; the two Jinja2
templates in paper/templates/ only lay them out. No published number is written here.

This module also holds the small readers of the data tree that cpreplicate.figures uses.
"""

from __future__ import annotations

import ast
import csv
import hashlib
import importlib.metadata
import inspect
import math
import os
import platform
import re
import struct
import subprocess
import textwrap
import unicodedata
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from cpreplicate import verdicts as V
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
from cpreplicate.files import read_json, write_text_atomic
from cpreplicate.stats import bootstrap_ci, iqm

EVAL_MODES = ("sample", "greedy")
NOT_RUN = "not run"

# =========================================================================================
# Reading the data tree
# =========================================================================================


def _parse_gamma(name: str, suffix: str = "") -> float | None:
    m = re.fullmatch(r"gamma-(.+)" + re.escape(suffix), name)
    if not m:
        return None
    try:
        return float(m.group(1))
    except ValueError:
        return None


def _read_json(path: Path) -> Any:
    try:
        return read_json(path)
    except (OSError, ValueError) as exc:
        raise BadInput(f"{path}: cannot read JSON ({exc.__class__.__name__}: {exc})") from exc


def _read_csv_columns(path: Path, header: Sequence[str]) -> list[list[str]]:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise BadInput(f"{path}: cannot read ({exc})") from exc
    if not rows or [c.strip() for c in rows[0]] != list(header):
        raise BadInput(f"{path}: expected header {','.join(header)}")
    return [r for r in rows[1:] if r]


def representative_seed(solved: Mapping[int | str, int | float | None], seeds: Sequence[int] | None = None) -> int:
    """The median seed by episodes to solve (Gym rule): seeds sorted by (solved_gym, seed)
    with an unsolved seed (None, or absent from `solved`) counted as +inf; the lower median
    (index (n - 1) // 2), so ties and even counts go to the lower seed."""
    table = {int(k): v for k, v in solved.items()}
    pool = sorted(int(s) for s in (seeds if seeds is not None else table))
    if not pool:
        raise ValueError("no seeds to choose from")

    def key(s: int) -> tuple[float, int]:
        v = table.get(s)
        return (math.inf if v is None else float(v), s)

    ranked = sorted(pool, key=key)
    return ranked[(len(ranked) - 1) // 2]


class RunData:
    """Lazy, cached access to one data/ tree. Missing parts read as None."""

    def __init__(self, data_dir: Path | str):
        self.root = Path(data_dir)
        if not self.root.is_dir():
            raise BadInput(f"{self.root}: data directory not found")
        self.train_dirs: dict[float, Path] = {}
        train = self.root / "train"
        if train.is_dir():
            for p in sorted(train.iterdir()):
                g = _parse_gamma(p.name)
                if g is not None and p.is_dir():
                    self.train_dirs[g] = p
        self.eval_files: dict[float, Path] = {}
        ev = self.root / "eval"
        if ev.is_dir():
            for p in sorted(ev.iterdir()):
                g = _parse_gamma(p.name, ".json")
                if g is not None and p.is_file():
                    self.eval_files[g] = p
        self._cache: dict[tuple, Any] = {}

    # ---- paths ----
    def train_dir(self, gamma: float) -> Path:
        return self.train_dirs.get(float(gamma), self.root / "train" / gamma_dirname(gamma))

    def eval_path(self, gamma: float) -> Path:
        return self.eval_files.get(float(gamma), self.root / "eval" / f"{gamma_dirname(gamma)}.json")

    def baseline_dir(self, controller: str) -> Path:
        return self.root / "baseline" / controller

    def gammas(self) -> list[float]:
        """Every gamma with training or evaluation data, highest first."""
        return sorted(set(self.train_dirs) | set(self.eval_files), reverse=True)

    def controllers(self) -> list[str]:
        base = self.root / "baseline"
        return sorted(p.name for p in base.iterdir() if p.is_dir()) if base.is_dir() else []

    # ---- files ----
    def _cached(self, key: tuple, fn):
        if key not in self._cache:
            self._cache[key] = fn()
        return self._cache[key]

    def summary(self, gamma: float) -> dict | None:
        path = self.train_dir(gamma) / "summary.json"
        return self._cached(("summary", float(gamma)), lambda: _read_json(path) if path.is_file() else None)

    def curves(self, gamma: float) -> dict[int, np.ndarray] | None:
        """seed -> steps of every episode, in episode order."""
        path = self.train_dir(gamma) / "curves.csv"

        def load() -> dict[int, np.ndarray] | None:
            if not path.is_file():
                return None
            rows = _read_csv_columns(path, ("seed", "episode", "steps"))
            try:
                arr = np.array([[int(a), int(b), int(c)] for a, b, c in rows], dtype=np.int64).reshape(-1, 3)
            except ValueError as exc:
                raise BadInput(f"{path}: non-integer value ({exc})") from exc
            out: dict[int, np.ndarray] = {}
            for seed in np.unique(arr[:, 0]):
                sub = arr[arr[:, 0] == seed]
                sub = sub[np.argsort(sub[:, 1], kind="stable")]
                out[int(seed)] = sub[:, 2].copy()
            return out

        return self._cached(("curves", float(gamma)), load)

    def timing(self, gamma: float) -> dict | None:
        """train/gamma-<G>/timing.json (wall time of the whole, batched training run)."""
        path = self.train_dir(gamma) / "timing.json"
        return self._cached(("timing", float(gamma)), lambda: _read_json(path) if path.is_file() else None)

    def evaluation(self, gamma: float) -> dict | None:
        path = self.eval_path(gamma)
        return self._cached(("eval", float(gamma)), lambda: _read_json(path) if path.is_file() else None)

    def baseline(self, controller: str) -> dict | None:
        """{"metrics": dict | None, "returns": np.ndarray | None}, or None if neither exists."""
        d = self.baseline_dir(controller)

        def load() -> dict | None:
            metrics = _read_json(d / "metrics.json") if (d / "metrics.json").is_file() else None
            returns = None
            if (d / "returns.csv").is_file():
                rows = _read_csv_columns(d / "returns.csv", ("trial", "env_seed", "return"))
                try:
                    returns = np.array([float(r[2]) for r in rows], dtype=np.float64)
                except (ValueError, IndexError) as exc:
                    raise BadInput(f"{d / 'returns.csv'}: bad row ({exc})") from exc
            if metrics is None and returns is None:
                return None
            return {"metrics": metrics, "returns": returns}

        return self._cached(("baseline", controller), load)


# ---- per-seed quantities from one summary.json / eval file ----


def _seeds(summary: dict | None) -> dict[int, dict]:
    if not summary:
        return {}
    return {int(k): v for k, v in sorted(summary.get("seeds", {}).items(), key=lambda kv: int(kv[0]))}


def budget(summary: dict) -> float:
    """Episode budget of a training run: params.max_episodes, else the longest seed."""
    p = summary.get("params") or {}
    if isinstance(p.get("max_episodes"), (int, float)):
        return float(p["max_episodes"])
    eps = [s.get("episodes", 0) for s in _seeds(summary).values()]
    return float(max(eps)) if eps else 0.0


def episodes_to_solve(summary: dict | None) -> tuple[dict[int, float], float]:
    """Per seed, Gym's episodes before solve (solved_gym); an unsolved seed counts as the
    budget (censored, larger than any solved value). Returns (values, budget)."""
    if not summary:
        return {}, math.nan
    b = budget(summary)
    return {s: (b if v.get("solved_gym") is None else float(v["solved_gym"])) for s, v in _seeds(summary).items()}, b


def solved_map(summary: dict | None) -> dict[int, int | None]:
    return {s: v.get("solved_gym") for s, v in _seeds(summary).items()}


def seed_episodes(summary: dict | None) -> list[float]:
    return [float(v["episodes"]) for v in _seeds(summary).values() if "episodes" in v]


def seed_minutes(summary: dict | None) -> list[float]:
    per = ((summary or {}).get("timing") or {}).get("per_seed_wall_seconds") or {}
    return [float(v) / 60.0 for _, v in sorted(per.items(), key=lambda kv: int(kv[0]))]


def wall_minutes(run: RunData, gamma: float) -> tuple[list[float], str]:
    """Training wall time in minutes and what the values range over: per seed from
    summary.json timing.per_seed_wall_seconds if present, else one value for the whole run
    (summary.json timing.wall_seconds or timing.json wall_seconds; the seeds of one gamma
    train together in one batched process, so this bounds one learner's time from above)."""
    summary = run.summary(gamma)
    per = seed_minutes(summary)
    if per:
        return per, "seeds"
    n = len(_seeds(summary))
    for t in (((summary or {}).get("timing") or {}), (run.timing(gamma) or {})):
        if isinstance(t.get("wall_seconds"), (int, float)):
            return [float(t["wall_seconds"]) / 60.0], f"run, {n} seeds trained together"
    return [], "seeds"


def eval_seed_means(evaluation: dict | None, mode: str) -> list[float]:
    m = ((evaluation or {}).get("modes") or {}).get(mode) or {}
    per = m.get("per_seed") or {}
    return [float(v["mean"]) for _, v in sorted(per.items(), key=lambda kv: int(kv[0]))]


def eval_across(evaluation: dict | None, mode: str) -> dict | None:
    m = ((evaluation or {}).get("modes") or {}).get(mode) or {}
    return m.get("across_seeds")


# =========================================================================================
# Claims
# =========================================================================================


def load_published(path: Path | str) -> dict:
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"{path}: published numbers file not found")
    try:
        pub = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise BadInput(f"{path}: not valid YAML ({exc.__class__.__name__})") from exc
    if not isinstance(pub, dict) or not isinstance(pub.get("claims"), list):
        raise BadInput(f"{path}: expected a mapping with a 'claims' list")
    for i, c in enumerate(pub["claims"]):
        for key in ("id", "section", "quote", "kind"):
            if key not in c:
                raise BadInput(f"{path}: claims[{i}] lacks '{key}'")
    return pub


def _const(pub: dict, name: str) -> Any:
    try:
        return pub["constants"][name]["value"]
    except (KeyError, TypeError) as exc:
        raise BadInput(f"published.yaml: constants.{name}.value missing") from exc


def _values(run: RunData, subj: Mapping[str, Any]) -> tuple[list[float] | None, str, str]:
    """(values or None, what they range over, where they come from) for one subject."""
    src = subj.get("source")
    if src == "baseline":
        d = run.baseline_dir(subj["controller"])
        b = run.baseline(subj["controller"])
        if b is None or b["returns"] is None:
            return None, "trials", f"{d / 'returns.csv'} missing"
        return list(b["returns"]), "trials", str(d / "returns.csv")
    g = subj.get("gamma")
    if src == "eval":
        path = run.eval_path(g)
        vals = eval_seed_means(run.evaluation(g), subj.get("mode", "sample"))
        if not vals:
            return None, "seeds", f"{path} missing or without mode {subj.get('mode', 'sample')!r}"
        return vals, "seeds", str(path)
    path = run.train_dir(g) / "summary.json"
    summary = run.summary(g)
    if src == "train_episodes":
        vals = seed_episodes(summary)
    elif src == "train_minutes":
        vals, over = wall_minutes(run, g)
        if summary is not None and not vals:
            return None, "seeds", f"{path}: no timing, and no {run.train_dir(g) / 'timing.json'}"
        if vals:
            return vals, over, str(path)
    else:
        raise BadInput(f"published.yaml: unknown subject source {src!r}")
    if not vals:
        return None, "seeds", f"{path} missing"
    return vals, "seeds", str(path)


def evaluate_claim(claim: Mapping[str, Any], pub: dict, run: RunData, confidence: float) -> V.Verdict:
    """Gather the reproduced data a claim's `subject` names and apply its kind's check."""
    kind = claim["kind"]
    subj = claim.get("subject") or {}
    unit = claim.get("unit", "")
    if kind == "mean_in_ci":
        vals, over, where = _values(run, subj)
        if vals is None:
            return V.not_run(where)
        ci = None
        if subj.get("source") == "eval" and abs(confidence - 0.95) < 1e-12:
            acr = eval_across(run.evaluation(subj["gamma"]), subj.get("mode", "sample"))
            if acr and acr.get("ci95") and acr.get("n") == len(vals):
                ci = acr["ci95"]  # the eval stage's own interval, so the report matches the file
        return V.check_mean_in_ci(float(claim["value"]), vals, confidence=confidence, over=over, unit=unit,
                                  spread=claim.get("spread"), ci=ci)
    if kind == "below_threshold":
        vals, over, where = _values(run, subj)
        if vals is None:
            return V.not_run(where)
        return V.check_below_threshold(float(claim["threshold"]), vals, confidence=confidence, over=over, unit=unit)
    if kind == "wall_time":
        vals, over, where = _values(run, subj)
        if vals is None:
            return V.not_run(where)
        return V.check_wall_time(float(claim["value"]), vals, confidence=confidence, unit=unit, over=over)
    if kind == "external":
        return V.check_external(float(claim["value"]), unit)
    if kind == "ratio":
        vals, over, where = _values(run, subj)
        if vals is None:
            return V.not_run(where)
        by_id = {c["id"]: c for c in pub["claims"]}
        ref = by_id[claim["reference"]]
        paper = by_id.get(claim.get("paper_reproduced", ""), {}).get("value")
        return V.check_ratio(float(claim["value"]), vals, float(ref["value"]), relation=claim["relation"],
                             form=claim["form"], confidence=confidence,
                             paper_value=None if paper is None else float(paper), over=over)
    if kind in ("never_perfect", "never_balances"):
        g = subj["gamma"]
        curves = run.curves(g)
        if not curves:
            return V.not_run(f"{run.train_dir(g) / 'curves.csv'} missing")
        if kind == "never_perfect":
            return V.check_never_perfect(int(claim["value"]), curves, int(_const(pub, "episode_cap")))
        return V.check_never_balances(curves, int(_const(pub, "gym_trials")))
    if kind == "monotone":
        metric = claim["metric"]
        per: dict[float, list[float]] = {}
        censor = None
        if metric == "episodes_to_solve":
            budgets = []
            for g in run.gammas():
                vals, b = episodes_to_solve(run.summary(g))
                if vals:
                    per[g] = list(vals.values())
                    budgets.append(b)
            censor = min(budgets) if budgets else None
            lower_better, statistic, label = True, "median", "episodes to solve"
        elif metric == "eval_mean":
            for g in run.gammas():
                vals = eval_seed_means(run.evaluation(g), subj.get("mode", "sample"))
                if vals:
                    per[g] = vals
            lower_better, statistic, label = False, "mean", "evaluation return"
        else:
            raise BadInput(f"published.yaml: claim {claim['id']}: unknown metric {metric!r}")
        return V.check_monotone(per, direction=claim["direction"], best_gamma=float(claim["best_gamma"]),
                                lower_is_better=lower_better, statistic=statistic, confidence=confidence,
                                censor=censor, label=label)
    if kind == "outperforms":
        b_vals, b_over, b_where = _values(run, claim["better"])
        w_vals, w_over, w_where = _values(run, claim["worse"])
        if b_vals is None or w_vals is None:
            return V.not_run(b_where if b_vals is None else w_where)
        refs = []
        for r in claim.get("references", []):
            vals, over, _ = _values(run, r)
            refs.append((r.get("label", r.get("controller", "reference")), vals, over))
        return V.check_outperforms(b_vals, w_vals, better_label=claim["better"].get("label", "better"),
                                   worse_label=claim["worse"].get("label", "worse"), confidence=confidence,
                                   better_over=b_over, worse_over=w_over, references=refs)
    raise BadInput(f"published.yaml: claim {claim['id']}: unknown kind {kind!r}")


# =========================================================================================
# Context pieces
# =========================================================================================


def _g(g: float) -> str:
    return repr(float(g))


def _stat_text(values: Sequence[float], confidence: float) -> str:
    m = float(np.mean(values))
    lo, hi = bootstrap_ci(values, "mean", confidence)
    return f"{V.fmt(m)} {V.fmt_ci((lo, hi))} (n = {len(values)})"


def sweep_rows(run: RunData, gammas: Sequence[float], confidence: float) -> tuple[list[dict], list[dict]]:
    train_rows, eval_rows = [], []
    for g in gammas:
        summary = run.summary(g)
        if summary is None:
            train_rows.append({"gamma": _g(g), "seeds": NOT_RUN, "solved": NOT_RUN, "median": NOT_RUN,
                               "iqm": NOT_RUN, "ci": NOT_RUN, "rep_seed": NOT_RUN, "budget": NOT_RUN})
        else:
            vals, b = episodes_to_solve(summary)
            sm = solved_map(summary)
            n = len(vals)
            k = sum(v is not None for v in sm.values())
            if n:
                arr = list(vals.values())

                def show(x: float) -> str:  # a censored value: unsolved within the budget
                    return "unsolved" if x >= b else V.fmt(x, 1)

                med = float(np.median(arr))
                lo, hi = bootstrap_ci(arr, "median", confidence)
                row = {"median": show(med), "iqm": show(iqm(arr)), "ci": f"[{show(lo)}, {show(hi)}]",
                       "rep_seed": str(representative_seed(sm, list(vals)))}
            else:
                row = {"median": "n/a", "iqm": "n/a", "ci": "n/a", "rep_seed": "n/a"}
            train_rows.append({"gamma": _g(g), "seeds": str(n), "budget": f"{b:g}",
                               "solved": f"{k}/{n} ({(k / n if n else 0):.0%})", **row})
        ev = run.evaluation(g)
        erow = {"gamma": _g(g), "trials": NOT_RUN}
        if ev is not None:
            erow["trials"] = str(ev.get("trials", "n/a"))
        for mode in EVAL_MODES:
            acr = eval_across(ev, mode)
            if acr:
                erow[mode] = (f"{V.fmt(acr['mean'])} {V.fmt_ci(acr['ci95'])}; median {V.fmt(acr['median'])}, "
                              f"IQM {V.fmt(acr['iqm'])} (n = {acr['n']})")
            else:
                erow[mode] = NOT_RUN
        eval_rows.append(erow)
    return train_rows, eval_rows


def field_docs(model: type) -> dict[str, str]:
    """Attribute docstrings (a string literal right after an annotated field) of a class."""
    try:
        src = textwrap.dedent(inspect.getsource(model))
        tree = ast.parse(src)
    except (OSError, TypeError, SyntaxError):
        return {}
    cls = next((n for n in tree.body if isinstance(n, ast.ClassDef)), None)
    out: dict[str, str] = {}
    if cls is None:
        return out
    body = cls.body
    for node, nxt in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
            out[node.target.id] = " ".join(nxt.value.value.split())
    return out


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
            for k, v in ((run.summary(g) or {}).get("params") or {}).items():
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


def _git_commit() -> str:
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    out = r.stdout.strip()
    return out if r.returncode == 0 and re.fullmatch(r"[0-9a-f]{40}", out) else "unknown"


_LIBS = ("cpreplicate", "torch", "numpy", "gymnasium", "matplotlib", "jinja2", "pyyaml", "pydantic")


def provenance(run: RunData, params_path: Path | None) -> dict:
    data_versions: dict[str, set[str]] = {}
    threads: set[str] = set()
    for g in run.gammas():
        s = run.summary(g) or {}
        for k, v in (s.get("versions") or {}).items():
            data_versions.setdefault(str(k), set()).add(str(v))
        if "threads" in s:
            threads.add(str(s["threads"]))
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
    return {
        "commit": _git_commit(),
        "params_file": params_file,
        "params_sha256": sha,
        "versions": versions,
        "threads": ", ".join(sorted(threads)) or "unknown",
        "machine": f"{platform.system()} {platform.release()} {platform.machine()}, {os.cpu_count()} CPUs",
        "python": platform.python_version(),
    }


def _width_fraction(png: Path, dpi: float, full_inches: float) -> float:
    """The PNG's width as a share of a two-panel figure's, so every figure keeps one scale."""
    head = png.read_bytes()[:24]
    if head[:8] != b"\x89PNG\r\n\x1a\n":
        return 1.0
    width_px = struct.unpack(">I", head[16:20])[0]
    return max(0.3, min(1.0, width_px / (dpi * full_inches)))


# =========================================================================================
# The context
# =========================================================================================


def build_context(
    data_dir: Path | str,
    params: Params,
    published_path: Path | str = Path("paper/published.yaml"),
    figures_dir: Path | str = Path("paper/figures"),
    *,
    params_path: Path | str | None = None,
    paper_dir: Path | str | None = None,
    errata_path: Path | str | None = None,
) -> dict:
    """Everything both report templates show, as pre-formatted strings.

    paper_dir (default: published_path's folder) is where the report is written; figure
    paths are relative to it. errata_path defaults to <paper_dir>/errata.yaml."""
    run = RunData(data_dir)
    published_path = Path(published_path)
    pub = load_published(published_path)
    paper_dir = Path(paper_dir) if paper_dir is not None else published_path.parent
    figures_dir = Path(figures_dir)
    errata_path = Path(errata_path) if errata_path is not None else paper_dir / "errata.yaml"
    confidence = params.report.confidence

    claims, headline = [], []
    for c in pub["claims"]:
        v = evaluate_claim(c, pub, run, confidence)
        row = {"id": c["id"], "section": str(c["section"]), "what": c.get("what", c["id"]),
               "quote": " ".join(str(c["quote"]).split()), "kind": c["kind"], "verdict": v.verdict,
               "reproduced": v.reproduced, "difference": v.difference, "evidence": v.evidence,
               "published": str(c.get("printed", c.get("value", "")))}
        claims.append(row)
        if "value" in c:
            headline.append(row)
    counts = {k: sum(c["verdict"] == k for c in claims) for k in V.VERDICTS}

    gammas = sorted(set(float(g) for g in params.train.gammas) | set(run.gammas()), reverse=True)
    sweep_train, sweep_eval = sweep_rows(run, gammas, confidence)

    from cpreplicate import figures as F  # matplotlib only when a report is built

    figs, missing = [], []
    for f in F.figure_catalog(params.figures.window):
        png, pdf = figures_dir / f"{f['name']}.png", figures_dir / f"{f['name']}.pdf"
        if png.is_file() and pdf.is_file():
            rel = Path(os.path.relpath(figures_dir, paper_dir)).as_posix()
            figs.append({**f, "png": f"{rel}/{f['name']}.png", "pdf": f"{rel}/{f['name']}.pdf",
                         "tex_width": RawLatex(f"{_width_fraction(png, F.DPI, 2 * F.PANEL_W):.2f}\\textwidth")})
        else:
            missing.append(f["name"])

    rules = [{"kind": k, "threshold": t, "rule": r} for k, t, r in V.RULES]
    rules.append({"kind": "representative seed", "threshold": "lower median",
                  "rule": "Figures 4 and 5 show one seed per gamma: seeds sorted by Gym episodes to solve "
                          "(unsolved = +inf), ties to the lower seed, the lower median taken"})
    rules.append({"kind": "episodes to solve", "threshold": "unsolved = budget",
                  "rule": "Gym's episodes before solve (summary.json solved_gym); an unsolved seed counts "
                          "as the episode budget in medians, IQMs and CIs"})

    return {
        "paper": pub.get("paper", ""),
        "data_dir": str(data_dir),
        "confidence": V.pct(confidence),
        "counts": counts,
        "counts_text": ", ".join(f"{n} {k}" for k, n in counts.items()),
        "n_claims": len(claims),
        "headline": headline,
        "claims": claims,
        "sweep_train": sweep_train,
        "sweep_eval": sweep_eval,
        "choices": choice_rows(params, run),
        "rules": rules,
        "errata": load_errata(errata_path),
        "provenance": provenance(run, Path(params_path) if params_path is not None else None),
        "figures": figs,
        "figures_missing": missing,
        "window": params.figures.window,
        "constants": {k: v.get("value") for k, v in (pub.get("constants") or {}).items()},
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
    if isinstance(value, RawLatex):
        return value
    out = []
    for ch in str(value):
        if ch in _LATEX_SPECIAL:
            out.append(_LATEX_SPECIAL[ch])
        elif ch in _LATEX_UNICODE:
            out.append(_LATEX_UNICODE[ch])
        elif ord(ch) < 128:
            out.append(ch)
        else:
            plain = unicodedata.normalize("NFKD", ch).encode("ascii", "ignore").decode()
            out.append(latex_escape(plain) if plain else "?")
    return RawLatex("".join(out))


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
    params_path: Path | str = Path("params.yaml"),
) -> list[Path]:
    """Write <paper_dir>/report.md and <paper_dir>/report.tex from <paper_dir>/templates/,
    with the published numbers of <paper_dir>/published.yaml and the figures of
    <paper_dir>/figures/. Returns the two paths."""
    paper_dir = Path(paper_dir)
    templates = paper_dir / "templates"
    for name in ("report.md.j2", "report.tex.j2"):
        if not (templates / name).is_file():
            raise BadInput(f"{templates / name}: report template not found")
    params = load_params(params_path)
    ctx = build_context(data_dir, params, paper_dir / "published.yaml", paper_dir / "figures",
                        params_path=params_path, paper_dir=paper_dir)
    md_env, tex_env = _environments(templates)
    md_text = md_env.get_template("report.md.j2").render(**ctx)
    tex_text = tex_env.get_template("report.tex.j2").render(**ctx)
    return [write_text_atomic(paper_dir / "report.md", md_text),
            write_text_atomic(paper_dir / "report.tex", tex_text)]
