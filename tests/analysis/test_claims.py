"""The claim model: published.yaml's schema (validated once, one-line errors), the one
dispatcher both the report and the sensitivity study decide through, and the analysis
package's imports (no circle, lazy imports included; no stage imported)."""

from __future__ import annotations

import ast
import copy
from pathlib import Path

import pytest
import yaml

from conftest import REPO
from cpreplicate.analysis import claims, study
from cpreplicate.analysis.claims import Published
from cpreplicate.analysis.gather import RunEvidence
from cpreplicate.analysis.loading import load_published
from cpreplicate.analysis.verdict import CHECK_KINDS, not_run
from cpreplicate.dataio.config import Params
from cpreplicate.errors import BadInput
from cpreplicate.dataio.formats import Label
from cpreplicate.stages.report import build_context
from study_synth import DEFAULT, cell
from study_synth import study as make_study

RAW = yaml.safe_load((REPO / "paper" / "published.yaml").read_text())


def test_the_committed_file_passes_the_schema():
    pub = load_published(REPO / "paper" / "published.yaml")
    assert [c.id for c in pub.claims] == [c["id"] for c in RAW["claims"]]
    assert all(c.kind in CHECK_KINDS[c.check] for c in pub.claims)
    assert isinstance(pub.claim("reinforce-train-episodes").value, int)  # printed as written, not 6579.0
    with pytest.raises(BadInput, match="no claim 'nope'"):
        pub.claim("nope")


def _set(*path, value):
    def change(raw):
        target = raw
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return change


def _drop(*path):
    def change(raw):
        target = raw
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]
    return change


BAD = [
    (_set("claims", 0, "kind", value="vibes"),
     "claim baseline-mean: kind: 'vibes' is not allowed; allowed: 'single-run', 'population', 'arithmetic', "
     "'external' or 'hardware'"),
    (_set("claims", 0, "check", value="mean_in_ci"), "claim baseline-mean: check: 'mean_in_ci' is not allowed; allowed: "
                                                     "'trial_mean', "),
    (_set("claims", 0, "colour", value="red"), "claim baseline-mean: unknown key 'colour'; allowed: id, section, quote, "),
    (_set("claims", 0, "subject", "source", value="moon"),
     "claim baseline-mean: subject.source: 'moon' is not allowed; allowed: 'baseline', 'eval', 'train', 'curves' or "
     "'leader'"),
    (_set("claims", 0, "subject", "controller", value="pid"), "subject.controller: 'pid' is not allowed; allowed: 'paper'"),
    (_set("claims", 0, "value", value="193.17"), "claim baseline-mean: value: '193.17' is not allowed; expected a number"),
    (_set("claims", 0, "kind", value="population"),
     "claim baseline-mean: check 'trial_mean' cannot decide a population claim; it decides single-run claims"),
    (_drop("claims", 0, "quote"), "claim baseline-mean: quote: required key missing"),
    (_drop("claims", 2, "outcome"), "claim reinforce-eval-gamma1: check 'outcome_share' needs 'outcome'"),
    (_set("claims", 1, "parents", value=["nope"]), "claim baseline-below-gym: parents 'nope' is not a claim"),
    (_set("claims", 7, "sensitivity", 0, "denominator", "config", value="alien"),
     "claim time-share-vs-leader: sensitivity[0].denominator.config: 'alien' is not allowed; allowed: 'leaderboard'"),
    (_set("claims", 9, "subject", "gamma", value="0.25"), "claim gamma025-never-perfect: subject.gamma: '0.25' is not "
                                                          "allowed; expected a number"),
    (_set("extra", value=1), "top level: unknown key 'extra'; allowed: paper, constants, claims"),
    (_set("constants", "gym_trials", "colour", value=1), "constants.gym_trials: unknown key 'colour'; allowed: value"),
]


@pytest.mark.parametrize("change, message", BAD)
def test_a_bad_published_yaml_is_one_line_naming_the_value_and_what_is_allowed(change, message, tmp_path):
    raw = copy.deepcopy(RAW)
    change(raw)
    path = tmp_path / "published.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    with pytest.raises(BadInput) as info:
        load_published(path)
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{path}: "), text
    assert message in text, text


def test_ids_are_unique_and_a_file_that_is_no_mapping_is_named(tmp_path):
    raw = copy.deepcopy(RAW)
    raw["claims"].append(copy.deepcopy(raw["claims"][0]))  # a copy: an alias is refused before the ids are read
    path = tmp_path / "published.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(BadInput, match="claim ids must be unique: baseline-mean"):
        load_published(path)
    path.write_text("- just a list\n")
    with pytest.raises(BadInput, match="expected a mapping"):
        load_published(path)


def test_the_published_path_is_a_params_key():
    assert Params().report.published == "paper/published.yaml"
    assert yaml.safe_load((REPO / "params.yaml").read_text())["report"]["published"] == "paper/published.yaml"
    # the only spelling of the path in code is the params default; no module derives it
    sources = {p.relative_to(REPO): p.read_text() for p in (REPO / "cpreplicate").rglob("*.py")}
    assert [str(n) for n, t in sources.items() if '"paper/published.yaml"' in t] == ["cpreplicate/dataio/config.py"]
    assert not [n for n, t in sources.items() for line in t.splitlines() if "__file__" in line and "paper" in line]


def test_the_report_and_the_study_decide_through_the_same_dispatcher(synthetic_data, monkeypatch):
    """claims.decide is the only dispatcher: the report calls it for every claim with the
    data tree's evidence, the sensitivity study for each of its claims with a cell's
    evidence, and each call follows the claim's own check."""
    calls: list[tuple[str, str, str]] = []
    real = claims.decide

    def spy(claim, evidence):
        calls.append((claim.id, claim.check, type(evidence).__name__))
        return real(claim, evidence)

    monkeypatch.setattr(claims, "decide", spy)
    pub = load_published(REPO / "paper" / "published.yaml")
    ctx = build_context(synthetic_data, Params(), REPO / "paper" / "published.yaml", REPO / "paper" / "figures",
                        paper_dir=REPO / "paper")
    report_calls = [c for c in calls if c[2] == "RunEvidence"]
    assert [c[0] for c in report_calls] == [c["id"] for c in ctx["claims"]] == [c.id for c in pub.claims]
    calls.clear()
    scores = study.score_study(make_study(default=cell("default", DEFAULT, 6000)), pub, None, resamples=5)
    assert {c[2] for c in calls} == {"CellEvidence"}
    assert [c[0] for c in calls] == list(study.CLAIMS) * len(scores["rules"])
    assert all(check == pub.claim(cid).check for cid, check, _ in calls)


def test_the_study_follows_each_claims_check(tmp_path):
    """A claim whose check a sensitivity cell cannot decide is named, not decided by id."""
    raw = copy.deepcopy(RAW)
    episodes = next(c for c in raw["claims"] if c["id"] == "reinforce-train-episodes")
    episodes["check"] = "trial_mean"  # a single-run check on baseline trials: a cell has none
    pub = Published.model_validate(raw)
    with pytest.raises(BadInput, match="claim reinforce-train-episodes: check 'trial_mean' cannot be decided from a "
                                       "sensitivity cell"):
        study.score_study(make_study(default=cell("default", DEFAULT, 6000)), pub, None, resamples=5)
    assert set(study.CellEvidence.checks()) < set(RunEvidence.checks()) == set(CHECK_KINDS)


def test_not_run_is_a_state_not_a_text():
    v = not_run("no data")
    assert not v.ran and v.label is Label.NOT_TESTED and v.verdict is Label.NOT_TESTED
    assert v.reproduced == Label.NOT_RUN.value  # what the report shows


# --- imports --------------------------------------------------------------------------------

PKG = REPO / "cpreplicate"
STAGES = {"baseline", "evaluate", "leader", "sensitivity", "figures", "report", "cli", "__main__"}


def _module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """cpreplicate modules `path` imports anywhere (function-level ones included)."""
    known = {_module_name(p) for p in PKG.rglob("*.py")}
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name in known}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("cpreplicate"):
            subs = {f"{node.module}.{a.name}" for a in node.names} & known
            found |= subs or {node.module}
    return found


def test_the_analysis_package_has_no_import_circle_and_imports_no_stage():
    graph = {_module_name(p): _imports(p) for p in PKG.rglob("*.py")}
    analysis = sorted(m for m in graph if m.startswith("cpreplicate.analysis"))
    assert "cpreplicate.analysis.study" in analysis and "cpreplicate.study" not in graph
    for mod in analysis:
        stages = {m for m in graph[mod] if m.rsplit(".", 1)[-1] in STAGES}
        assert not stages, f"{mod} imports the stage modules {sorted(stages)}"

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for nxt in graph.get(start, ()):
            if nxt == goal or (nxt not in seen and not seen.add(nxt) and reaches(nxt, goal, seen)):
                return True
        return False

    circles = [m for m in analysis if reaches(m, m, set())]
    assert not circles, f"import circles through {circles}"


def test_published_yaml_is_read_as_params_yaml_is(tmp_path):
    """One YAML reader for the project's files: YAML 1.2 as DVC reads it, a duplicate key or an
    alias an error (PyYAML's 1.1 loader took the last of two keys silently)."""
    text = (REPO / "paper" / "published.yaml").read_text()
    path = tmp_path / "published.yaml"
    path.write_text(text.replace("claims:", "title: x\ntitle: y\nclaims:", 1))
    with pytest.raises(BadInput, match="duplicate|Duplicate"):
        load_published(path)
