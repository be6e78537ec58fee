"""The report: tables well formed, verdicts follow the data, LaTeX compiles."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from conftest import REPO
from cpreplicate.dataio.config import Params
from cpreplicate.errors import BadInput
from cpreplicate.stages.figures import render_figures
from cpreplicate.stages.report import build_context, field_docs, latex_escape, render_report
from cpreplicate.dataio.config import TrainParams

PUBLISHED = yaml.safe_load((REPO / "paper" / "published.yaml").read_text())
CLAIMS = {c["id"]: c for c in PUBLISHED["claims"]}


def _cells(line: str) -> list[str]:
    return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]


def pipe_tables(md: str) -> dict[str, list[list[str]]]:
    """heading -> rows (header first, the --- row dropped) of the first table under it."""
    tables: dict[str, list[list[str]]] = {}
    heading, rows = None, None
    for line in md.splitlines() + [""]:
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
        if line.startswith("|"):
            rows = rows if rows is not None else []
            rows.append(_cells(line))
        elif rows is not None:
            assert len(rows) >= 2 and all(set(c) <= set("-: ") for c in rows[1]), f"bad table under {heading}"
            tables.setdefault(heading, [rows[0]] + rows[2:])
            rows = None
    return tables


def render(data: Path, paper: Path, tmp_path: Path) -> str:
    params = tmp_path / "params.yaml"
    md, tex, seeds_md, seeds_tex, *metrics = render_report(
        data, paper, params if params.exists() else None, published=paper / "published.yaml", allow_partial=True)
    assert md == paper / "report.md" and tex == paper / "report.tex"
    assert seeds_md == paper / "seeds.md" and seeds_tex == paper / "seeds.tex"
    assert metrics and all(p.parent == paper / "metrics" for p in metrics)
    return md.read_text()


RESULTS = "Published and reproduced"  # the table of every claim: published, ours, verdict, p


def results_of(md: str) -> dict[str, dict[str, str]]:
    """The results table: claim id -> {column: cell}."""
    rows = pipe_tables(md)[RESULTS]
    head = rows[0]
    return {re.match(r"`([^`]+)`", r[head.index("Claim")]).group(1): dict(zip(head, r)) for r in rows[1:]}


def verdicts_of(md: str) -> dict[str, str]:
    return {cid: r["Verdict"] for cid, r in results_of(md).items()}


def sections(md: str, level: int = 2) -> list[tuple[str, str]]:
    """(heading, body) of each heading of exactly this level, in order; the body runs to the
    next heading of this level or higher."""
    marks = "#" * level
    parts = re.split(rf"^({marks} .*)$", md, flags=re.M)
    out = []
    for i in range(1, len(parts), 2):
        body = re.split(rf"^#{{1,{level}}} ", parts[i + 1], maxsplit=1, flags=re.M)[0]
        out.append((parts[i][level + 1:].strip(), body))
    return out


def claim_sections(md: str) -> dict[str, dict[str, str]]:
    """Each claim's subsection: id -> {"heading", "quote", and each "- **Field:** text" item}."""
    out = {}
    for heading, body in sections(md, 3):
        m = re.match(r"C\d+\. ", heading)
        if not m:
            continue
        quote = next(ln for ln in body.splitlines() if ln.startswith("> "))
        cid = re.search(r"\(Section [^;]*; `([^`]+)`", quote).group(1)
        fields = {"heading": heading, "quote": quote, "body": body}
        fields |= {f: v for f, v in re.findall(r"^- \*\*([^*]+):\*\* (.*)$", body, flags=re.M)}
        out[cid] = fields
    return out


def test_tables_are_well_formed(synthetic_data, paper_dir, tmp_path):
    md = render(synthetic_data, paper_dir, tmp_path)
    tables = pipe_tables(md)
    for heading in (RESULTS, "Training", "Final evaluation", "Claims checklist", "Claim kinds", "Appendix D. Provenance",
                    "The baselines and LQR"):
        assert heading in tables, heading
    for heading, rows in tables.items():
        for r in rows:
            assert len(r) == len(rows[0]), (heading, r)
    results = tables[RESULTS]
    claims = PUBLISHED["claims"]
    assert [r[0] for r in results[1:]] == [f"C{i}" for i in range(1, len(claims) + 1)]  # numbered, in the paper's order
    assert [r[2] for r in results[1:]] == [str(c.get("printed", c.get("value", "stated, no number"))) for c in claims]
    checklist = tables["Claims checklist"]
    assert [r[3] for r in checklist[1:]] == [c["kind"] for c in claims]
    assert [r[1].split("`")[1] for r in checklist[1:]] == [c["id"] for c in claims]
    words = ("confirmed", "consistent", "contradicted", "undetermined", "untestable as stated", "not tested")
    for r, c in zip(results[1:], claims):
        assert r[4] in words, r
        if r[3] == "not run":  # the fixture has no data for it (no leader stage)
            assert r[4] == "not tested", r
        # a single run is placed among ours: never "confirmed", unless by an equivalence test (TOST)
        if c["kind"] == "single-run" and c["check"] != "trial_mean":
            assert r[4] != "confirmed", r
    # every claim has its subsection, which quotes the paper and says what its check could detect
    subs = claim_sections(md)
    assert list(subs) == [c["id"] for c in claims]
    for c in claims:
        s = subs[c["id"]]
        assert " ".join(c["quote"].split()) in s["quote"]
        assert s["Verdict"].split(" (")[0] == verdicts_of(md)[c["id"]]
        assert s["Could detect"].strip() and s["Ours"] == results_of(md)[c["id"]]["Ours"]
    # the multiplicity sensitivity: each test's p and its Holm adjustment, and a statement in the method
    cells = [r[5] for r in results[1:]]
    assert all(re.fullmatch(r"no test|\S+ \(Holm \S+\)", c) for c in cells), cells
    assert any(c != "no test" for c in cells)
    assert "Holm's step-down adjustment over the" in dict(sections(md, 3))["How a claim is judged"]


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_the_summary_comes_first_and_gives_every_claims_verdict(synthetic_data, paper_dir, tmp_path):
    """A ReScience-style report: the summary is the first section and names each claim (in a
    plain sentence) with its verdict word; the sections follow in the paper's order."""
    md = render(synthetic_data, paper_dir, tmp_path)
    heads = [h for h, _ in sections(md)]
    assert heads[0] == "Summary"
    order = ["Summary", "The claims", "Method", "The gamma sweep", "Results, claim by claim", "Beyond the paper",
             "Limitations", "Appendix A. Every seed", "Appendix B. How the verdicts are decided"]
    assert [h for h in heads if h in order] == order
    summary = dict(sections(md))["Summary"]
    rows = pipe_tables("## Summary\n" + summary)["Summary"]
    verdicts = verdicts_of(md)
    got = {re.search(r"\(`([^`]+)`\)\.$", r[1]).group(1): r[2] for r in rows[1:]}
    assert got == verdicts and list(got) == [c["id"] for c in PUBLISHED["claims"]]
    for r, c in zip(rows[1:], PUBLISHED["claims"]):
        assert r[1].startswith(c.get("plain", c.get("what", c["id"])).rstrip("."))
    assert "What explains the differences." in summary and "The sensitivity study was not run" in summary
    _write_synthetic_scores(synthetic_data)
    from cpreplicate.analysis import study

    md = render(synthetic_data, paper_dir, tmp_path)
    summary = dict(sections(md))["Summary"]
    assert study.explain_paragraph(json.loads((synthetic_data / "sensitivity" / "scores.json").read_text())) in summary
    assert len(summary.split()) < 900  # about a page
    # the limitations come from the data: the undetermined claims are named there
    und = [cid for cid, v in verdicts_of(md).items() if v == "undetermined"]
    assert und and all(cid in dict(sections(md))["Limitations"] for cid in und)


MAX_CELL = 300


def _all_cells(md: str) -> list[tuple[str, str]]:
    return [(h, c) for h, rows in pipe_tables(md).items() for r in rows for c in r]


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_no_table_cell_is_longer_than_a_short_paragraph(synthetic_data, paper_dir, tmp_path):
    """Long text goes into prose (the claim subsections, the appendix lists), not into a table
    cell: in the generated reports and in the committed ones."""
    _write_synthetic_scores(synthetic_data)
    (paper_dir / "errata.yaml").write_text(
        "- {where: Eq. 1, printed: 'a', corrected: 'b', why: '" + "a long reason " * 40 + "'}\n")
    render(synthetic_data, paper_dir, tmp_path)
    for path in [paper_dir / "report.md", paper_dir / "seeds.md", REPO / "paper" / "report.md", REPO / "paper" / "seeds.md"]:
        md = path.read_text()
        cells = _all_cells(md)
        assert cells, path
        long = [(h, len(c), c[:80]) for h, c in cells if len(c) > MAX_CELL]
        assert not long, (path, long)


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_the_per_seed_tables_live_in_their_own_file(make_data, paper_dir, tmp_path):
    """seeds.md (and seeds.tex) hold one row per seed of every gamma trained; report.md none."""
    from cpreplicate.dataio.rundata import RunData, seeds_of

    data = make_data(seeds=(0, 1, 2, 5))
    paths = render_report(data, paper_dir, None, published=paper_dir / "published.yaml", allow_partial=True)
    assert [p.name for p in paths[:4]] == ["report.md", "report.tex", "seeds.md", "seeds.tex"]
    seeds_md, report_md = (paper_dir / "seeds.md").read_text(), (paper_dir / "report.md").read_text()
    seeds_tex = (paper_dir / "seeds.tex").read_text()
    run = RunData(data)
    tables = pipe_tables(seeds_md)
    for g in run.gammas():
        want = sorted(str(s) for s in seeds_of(run.summary(g)))
        assert sorted(r[0] for r in tables[f"gamma = {g!r}"][1:]) == want
        assert f"$\\gamma$ = {g!r}" in seeds_tex
    n = sum(len(seeds_of(run.summary(g))) for g in run.gammas())
    assert seeds_tex.count(r"\tabularnewline") == n + len(run.gammas())  # a header per gamma, a row per seed
    seed_header = re.compile(r"^\| seed \| episodes \|", re.M)
    assert len(seed_header.findall(seeds_md)) == len(run.gammas()) and not seed_header.search(report_md)
    assert not any(h.startswith("gamma = ") for h in pipe_tables(report_md))
    assert f"({n} rows)" in report_md and "(seeds.md)" in report_md


def test_multiplicity_names_the_verdicts_holm_would_undo():
    from cpreplicate.stages.report import multiplicity_text

    rows = [{"id": "a", "verdict": "confirmed", "p_value": 0.001}, {"id": "b", "verdict": "contradicted", "p_value": 0.04},
            {"id": "c", "verdict": "undetermined", "p_value": 0.3}, {"id": "d", "verdict": "consistent", "p_value": None}]
    text = multiplicity_text(rows, 0.05)
    assert "1 of the 2 verdicts decided by a test (confirmed or contradicted) keeps its word under it; b (contradicted, " \
           "Holm p 0.08) would be undetermined." in text
    assert [r["p"] for r in rows] == ["0.001 (Holm 0.003)", "0.04 (Holm 0.08)", "0.3 (Holm 0.3)", "no test"]
    assert rows[1]["p_sentence"] == "p = 0.04, Holm-adjusted 0.08" and rows[3]["p_sentence"] == "no test p-value"
    assert "every verdict decided by a test (confirmed or contradicted; 1) keeps its word" in multiplicity_text(rows[:1], 0.05)


def test_missing_parts_say_not_run(synthetic_data, paper_dir, tmp_path):
    md = render(synthetic_data, paper_dir, tmp_path)
    ev = {r[0]: r for r in pipe_tables(md)["Final evaluation"][1:]}
    assert ev["0.1"][2] == "not run" and ev["0.1"][3] == "not run"  # the fixture has no eval for 0.1
    assert ev["1.0"][2].startswith("200.00")
    train = {r[0]: r for r in pipe_tables(md)["Training"][1:]}
    assert train["0.25"][1] == "not run"  # in params' default gammas, not in the data
    assert train["1.0"][2].startswith("3/3 (100%) [") and train["0.1"][2].startswith("0/3 (0%) [")
    assert verdicts_of(md)["gamma025-never-perfect"] == "not tested"  # no data: not tested, not inconclusive
    assert not re.search(r"^## .*Errata", md, re.M)


@pytest.mark.slow
def test_verdicts_follow_the_data(make_data, paper_dir, tmp_path):
    ten = tuple(range(10))
    base = make_data("base", seeds=ten)
    v = verdicts_of(render(base, paper_dir, tmp_path))
    assert v["baseline-mean"] == "contradicted"  # fixture's baseline mean 185, sd 4: 8 steps beyond the 3.4 margin
    assert v["baseline-below-gym"] == "confirmed"
    assert v["reinforce-eval-gamma1"] == "undetermined"  # 10 seeds: not even 0 of 10 would be rare
    assert v["gamma01-never-balances"] == "undetermined"  # 10 of 10 never above 30 steps, but only 10
    assert v["gamma-ordering-episodes"] == "confirmed"  # every seed: 1.0 before 0.5 before 0.1
    assert v["reinforce-beats-physics"] == "confirmed"  # expected return 200 against 185
    assert v["gamma1-perfect-reward"] == "confirmed"  # 10 of 10 seeds perfect: CP lower bound 0.69 > 0.5
    assert v["cart-velocity-benchmark"] == "confirmed"
    assert v["low-gamma-fails"] == "confirmed"  # 0/10 solved at gamma 0.1, most seeds at 0.5

    flipped = make_data(
        "flipped",
        seeds=ten,
        baseline_means={"paper": CLAIMS["baseline-mean"]["value"], "pole-and-cart": 150.0, "lqr": 200.0},
        learn_at={1.0: 40, 0.5: 250, 0.1: 30},  # now gamma 0.1 learns, and gamma 0.5 does not
        eval_means={1.0: 150.0},
    )
    md = render(flipped, paper_dir, tmp_path)
    v2 = verdicts_of(md)
    assert v2["baseline-mean"] == "confirmed"  # equivalent to the published mean within its TOST margin
    # 0 of 10 perfect / never balancing: rare, but 10 seeds cannot show it is rarer than 5%
    assert v2["reinforce-eval-gamma1"] == "undetermined"
    assert v2["gamma01-never-balances"] == "undetermined"
    detect = detect_of(md)
    assert "72 seeds would let it call the paper's outcome rare" in detect["reinforce-eval-gamma1"]
    # gamma 0.1 now learns fastest, but that is low-gamma-fails' business: among gamma >= 0.5, 1.0 beats 0.5
    assert v2["gamma-ordering-episodes"] == "confirmed"
    assert v2["gamma1-perfect-reward"] == "contradicted"  # 0 of 10 seeds perfect
    assert v2["low-gamma-fails"] == "contradicted"  # 10/10 solved at 0.1, 0/10 at 0.5
    assert v2["reinforce-beats-physics"] == "contradicted"
    assert v2["cart-velocity-benchmark"] == "contradicted"


def evidence_of(md: str, column: str = "Evidence") -> dict[str, str]:
    return {cid: s[column] for cid, s in claim_sections(md).items()}


def detect_of(md: str) -> dict[str, str]:
    return evidence_of(md, "Could detect")


def test_tally_counts_each_word_separately(synthetic_data, paper_dir, tmp_path):
    md = render(synthetic_data, paper_dir, tmp_path)
    testable = [c for c in PUBLISHED["claims"] if c["kind"] in ("single-run", "population")]
    words = ("confirmed", "consistent", "contradicted", "undetermined", "untestable as stated")
    m = re.search(r"\*\*Verdicts over all (\d+) claims\*\*, each word counted on its own: (.*?)\.\n", md, re.S)
    assert m and int(m.group(1)) == len(PUBLISHED["claims"])
    counts = dict((w, int(n)) for n, w in re.findall(r"(\d+) ([a-z ]+?)(?:,|$)", " ".join(m.group(2).split())))
    assert set(words) <= set(counts)  # every word is counted, even at 0
    v = verdicts_of(md)
    for w in set(counts):
        assert counts[w] == sum(x == w for x in v.values()), w
    assert sum(counts.values()) == len(PUBLISHED["claims"])
    assert counts.get("not tested", 0) == sum(x == "not tested" for x in v.values()) > 0  # the fixture is partial
    assert f"Of these, the {len(testable)} single-run and population claims" in md
    kinds = {r[0]: r for r in pipe_tables(md)["Claim kinds"][1:]}
    assert kinds["external"][3] == "no" and kinds["single-run"][3] == "yes"
    assert int(kinds["external"][2]) == sum(c["kind"] == "external" for c in PUBLISHED["claims"])


@pytest.mark.slow
def test_no_verdict_changes_with_the_budget_placeholder(make_data, paper_dir, tmp_path, monkeypatch):
    """Unsolved runs are censored: doubling the number that would stand in for them (the
    budget) changes no verdict. (The data have unsolved seeds at gamma 0.5 and 0.1.)"""
    from cpreplicate.dataio import rundata

    data = make_data(seeds=tuple(range(6)), learn_at={1.0: 40, 0.5: 150, 0.25: None, 0.1: None})
    first = verdicts_of(render(data, paper_dir, tmp_path))
    real = rundata.budget
    monkeypatch.setattr(rundata, "budget", lambda summary: 2 * real(summary))
    second = verdicts_of(render(data, paper_dir, tmp_path))
    assert second == first
    assert "unsolved" in (paper_dir / "report.md").read_text()


def test_collapse_and_appendix(make_data, paper_dir, tmp_path):
    data = make_data(eval_means={1.0: 12.0, 0.5: 200.0})  # gamma 1 learned in training, evaluates at 12 steps
    md = render(data, paper_dir, tmp_path)
    rows = {r[0]: r for r in pipe_tables(md)["Collapse"][1:]}
    assert rows["1.0"][2].startswith("3/3 [") and rows["1.0"][3].startswith("0/3")
    assert rows["0.5"][2].startswith("0/3") and rows["0.1"][1] == "not run"
    tables = pipe_tables((paper_dir / "seeds.md").read_text())
    for g in ("1.0", "0.5", "0.1"):
        t = tables[f"gamma = {g}"]
        assert [r[0] for r in t[1:]] == ["0", "1", "2"]
    assert {r[-1] for r in tables["gamma = 1.0"][1:]} == {"collapsed"}
    assert {r[-1] for r in tables["gamma = 0.1"][1:]} == {"not evaluated"}


def test_choices_come_from_params_and_docstrings(synthetic_data, paper_dir, tmp_path):
    (tmp_path / "params.yaml").write_text("train:\n  lr: 0.005\n  gammas: [1.0, 0.5, 0.1]\n")
    md = render(synthetic_data, paper_dir, tmp_path)
    appendix = dict(sections(md))["Appendix C. What the paper left unspecified, and what this run chose"]
    train = appendix.split("**train**", 1)[1].split("\n**", 1)[0]
    rows = {k: v for k, v in re.findall(r"^- `([^`]+)` = (.*)$", train, flags=re.M)}
    docs = field_docs(TrainParams)
    assert set(TrainParams.model_fields) <= set(rows)
    assert rows["lr"] == f"0.005 (the data: 0.01): {docs['lr']}" and docs["lr"]  # params differ from the data's
    assert "0.25" not in {r[0] for r in pipe_tables(md)["Training"][1:]}
    prov = "\n".join(l for l in md.splitlines() if "sha256" in l)
    assert re.search(r"sha256 `[0-9a-f]{64}`", prov)


def test_errata_section(synthetic_data, paper_dir, tmp_path):
    (paper_dir / "errata.yaml").write_text(
        "- where: Eq. 20\n  printed: W^[l]T\n  corrected: W^[l+1]T\n  why: the layer index | is off by one\n")
    md = render(synthetic_data, paper_dir, tmp_path)
    errata = dict(sections(md))["Appendix E. Errata"]
    assert "- **Eq. 20.** Printed: `W^[l]T`. Corrected: `W^[l+1]T`. the layer index | is off by one" in errata
    tex = (paper_dir / "report.tex").read_text()
    assert r"W\textasciicircum{}[l+1]T" in tex


def test_missing_inputs_raise_badinput(synthetic_data, paper_dir, tmp_path):
    with pytest.raises(BadInput, match="no-such-data"):
        render_report(tmp_path / "no-such-data", paper_dir, None, allow_partial=True)
    with pytest.raises(BadInput, match="published.yaml"):
        build_context(synthetic_data, Params(), tmp_path / "nope" / "published.yaml", tmp_path / "figs")


def test_latex_escape():
    assert latex_escape("a_b & 5% #1 $x$ {y} ~ ^") == (
        r"a\_b \& 5\% \#1 \$x\$ \{y\} \textasciitilde{} \textasciicircum{}")
    assert latex_escape("γ ± ≥") == r"\ensuremath{\gamma} \ensuremath{\pm} \ensuremath{\geq}"
    assert latex_escape("café ☃") == "cafe ?"


def test_no_published_number_is_restated_in_code_or_templates():
    texts = {p: p.read_text() for p in [REPO / "cpreplicate" / f for f in ("stages/report.py", "stages/figures/__init__.py", "stages/figures/panels.py")]
             + sorted((REPO / "cpreplicate" / "analysis").glob("*.py"))
             + sorted((REPO / "paper" / "templates").glob("*.j2"))}
    for c in PUBLISHED["claims"]:
        for key in ("value", "spread"):
            v = c.get(key)
            if v is None or float(v) in (0.0, 1.0, 12.0, 100.0, 195.0, 200.0):
                continue  # too generic to search for
            for s in {f"{v}", f"{v:,}"} - {"0.05"}:
                for p, t in texts.items():
                    assert not re.search(rf"(?<![\d.]){re.escape(s)}(?![\d])", t), (c["id"], s, p.name)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex not installed")
def test_latex_compiles_with_figures(synthetic_data, paper_dir, tmp_path):
    (paper_dir / "errata.yaml").write_text("- {where: 'Sec. 4', printed: '50% & #1', corrected: 'x_1', why: '~ test {a}'}\n")
    render_figures(synthetic_data, paper_dir / "figures", allow_partial=True)
    render_report(synthetic_data, paper_dir, None, allow_partial=True)
    tex = (paper_dir / "report.tex").read_text()
    manifest = json.loads((paper_dir / "figures" / "manifest.json").read_text())
    for f in manifest["figures"]:  # each figure drawn once, with its own label
        assert tex.count(f"figures/{f['pdf']}}}") == 1, f["name"]
    assert tex.count(r"\includegraphics") == len(manifest["figures"]) == 8  # performance-profile, km-episodes too
    for name in ("report", "seeds"):
        r = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", f"{name}.tex"],
                           cwd=paper_dir, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout[-3000:]
        assert (paper_dir / f"{name}.pdf").stat().st_size > 10_000
        used = set(re.findall(r"\\usepackage(?:\[[^]]*\])?\{([^}]*)\}", (paper_dir / f"{name}.tex").read_text()))
        assert used <= {"booktabs", "graphicx", "longtable"}
    # no Markdown leaks into the LaTeX: code spans became \texttt, no bold or link syntax
    body = tex.split(r"\begin{document}", 1)[1]
    assert "`" not in body.replace("``", "").replace("`{}", "") and "**" not in body and "](" not in body


@pytest.mark.slow
def test_hardware_claim_reads_the_reference_timing(synthetic_data, paper_dir, tmp_path):
    """The paper's time per episode against the reference loop's measured time per step over
    the gamma = 1 runs' episode-length mix."""
    import numpy as np

    from cpreplicate.dataio.rundata import RunData

    timing = tmp_path / "timing.json"
    timing.write_text(json.dumps({"seconds_per_step": 2e-4}))
    render_report(synthetic_data, paper_dir, None, reference_timing=timing, allow_partial=True)
    row = results_of((paper_dir / "report.md").read_text())["reinforce-train-minutes"]
    mix = np.median([np.mean(c) for c in RunData(synthetic_data).curves(1.0).values()])
    k = CLAIMS["reinforce-train-minutes"]["value"] * 60 / CLAIMS["reinforce-train-episodes"]["value"] / (mix * 2e-4)
    assert row["Ours"] == f"k = {k:.2f} (reference loop, this machine)"
    assert row["Verdict"] == ("consistent" if 0.5 <= k <= 10 else "inconsistent")
    render_report(synthetic_data, paper_dir, None, reference_timing=tmp_path / "absent.json", allow_partial=True)
    assert results_of((paper_dir / "report.md").read_text())["reinforce-train-minutes"]["Ours"] == "not run"
    timing.write_text(json.dumps({"seconds_per_step": "fast"}))
    with pytest.raises(BadInput, match="seconds_per_step"):
        render_report(synthetic_data, paper_dir, None, reference_timing=timing, allow_partial=True)


@pytest.mark.slow
def test_rendering_twice_gives_identical_files(synthetic_data, paper_dir, tmp_path):
    first = [p.read_bytes() for p in render_report(synthetic_data, paper_dir, None, allow_partial=True)]
    second = [p.read_bytes() for p in render_report(synthetic_data, paper_dir, None, allow_partial=True)]
    assert first == second and all(len(b) > 1000 for b in first[:2])  # the report; then the small metrics files


# --- diverged learners (item 5) ----------------------------------------------------------


def test_diverged_seeds_are_counted_and_named(make_data, paper_dir, tmp_path):
    data = make_data(diverged={1.0: [1]})
    md = render(data, paper_dir, tmp_path)
    train = pipe_tables(md)["Training"]
    head = train[0]
    row = {r[0]: r for r in train[1:]}["1.0"]
    assert row[head.index("diverged")] == "1/3"
    assert row[head.index("solved (Gym rule)")].startswith("2/3 (67%) [")  # a diverged run counts as not solved
    assert {r[0]: r for r in train[1:]}["0.5"][head.index("diverged")] == "0/3"
    ev = evidence_of(md)
    for cid in ("reinforce-eval-gamma1", "reinforce-train-episodes", "gamma-ordering-episodes", "gamma1-fastest"):
        assert "1 diverged seed" in ev[cid] and "gamma 1.0: seed 1" in ev[cid], cid
    assert "diverged" not in ev["baseline-mean"]


# --- provenance (item 22) ----------------------------------------------------------------


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True, text=True).stdout.strip()


@pytest.fixture
def code_repo(tmp_path) -> Path:
    repo = tmp_path / "repo"
    (repo / "cpreplicate").mkdir(parents=True)
    (repo / "cpreplicate" / "x.py").write_text("x = 1\n")
    (repo / "params.yaml").write_text("{}\n")
    _git(repo, "init", "-q")
    _git(repo, "-c", "user.email=t@example.invalid", "-c", "user.name=t", "add", ".")
    _git(repo, "-c", "user.email=t@example.invalid", "-c", "user.name=t", "commit", "-qm", "code")
    return repo


@pytest.mark.slow
def test_report_names_the_code_commit_and_flags_a_dirty_tree(synthetic_data, paper_dir, tmp_path, code_repo,
                                                            monkeypatch):
    monkeypatch.chdir(code_repo)
    code = _git(code_repo, "rev-parse", "HEAD")
    clean = render(synthetic_data, paper_dir, tmp_path)
    assert f"code commit: `{code}`" in clean and "dirty" not in clean
    # committing outputs (not code) keeps the named commit: a clean re-run gives the same bytes
    (code_repo / "report.md").write_text(clean)
    _git(code_repo, "-c", "user.email=t@example.invalid", "-c", "user.name=t", "add", "report.md")
    _git(code_repo, "-c", "user.email=t@example.invalid", "-c", "user.name=t", "commit", "-qm", "outputs")
    assert render(synthetic_data, paper_dir, tmp_path) == clean
    (code_repo / "cpreplicate" / "x.py").write_text("x = 2\n")
    dirty = render(synthetic_data, paper_dir, tmp_path)
    assert f"**Warning, dirty: results may not match commit {code}:**" in dirty
    assert "uncommitted changes: cpreplicate/x.py" in dirty
    tex = (paper_dir / "report.tex").read_text()
    assert f"Warning, dirty: results may not match commit {code}" in tex


def test_provenance_without_git_says_unknown(synthetic_data, paper_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "no-bin"))
    md = render(synthetic_data, paper_dir, tmp_path)
    assert "code commit: `unknown` (unknown: no git" in md and "Warning" not in md


# --- structure (item 23) -----------------------------------------------------------------


@pytest.mark.parametrize("module, forbidden", [
    ("cpreplicate.stages.report", ("cpreplicate.stages.figures", "matplotlib")),
    ("cpreplicate.stages.figures", ("cpreplicate.stages.report", "jinja2")),
])
@pytest.mark.slow
def test_report_and_figures_do_not_import_each_other(module, forbidden):
    code = f"import sys, {module}; print([m for m in {list(forbidden)!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(REPO)}).stdout.strip()
    assert out == "[]", out


@pytest.mark.slow
def test_report_reads_the_figures_manifest(synthetic_data, paper_dir, tmp_path):
    render_figures(synthetic_data, paper_dir / "figures", allow_partial=True)
    manifest = json.loads((paper_dir / "figures" / "manifest.json").read_text())
    md = render(synthetic_data, paper_dir, tmp_path)
    numbers = []
    for f in manifest["figures"]:  # each drawn once, numbered in the order drawn
        assert md.count(f"(figures/{f['png']})") == 1 and md.count(f"*{f['caption']}*") == 1, f["name"]
        numbers.append(int(re.search(rf"!\[Figure (\d+): {re.escape(f['title'])}\]", md).group(1)))
    assert sorted(numbers) == list(range(1, len(numbers) + 1))
    drawn = [int(n) for n in re.findall(r"^!\[Figure (\d+):", md, flags=re.M)]
    assert drawn == sorted(drawn)
    # a claim shows the figure its published.yaml entry names, drawn at its first claim
    subs = claim_sections(md)
    assert "(figures/baseline-returns.png)" in subs["baseline-mean"]["body"]
    assert "(figures/baseline-returns.png)" not in subs["reinforce-beats-physics"]["body"]
    assert re.match(r"Figure \d+ \(Baseline controllers' returns\)", subs["reinforce-beats-physics"]["Figures"])
    manifest["figures"][0]["title"] = "A title only the manifest knows"
    (paper_dir / "figures" / "manifest.json").write_text(json.dumps(manifest))
    assert ": A title only the manifest knows](" in render(synthetic_data, paper_dir, tmp_path)
    (paper_dir / "figures" / "figure4.pdf").unlink()
    with pytest.raises(BadInput, match=r"manifest\.json: lists figure4\.pdf, but .* does not exist"):
        render(synthetic_data, paper_dir, tmp_path)
    (paper_dir / "figures" / "manifest.json").unlink()
    assert "No figures: " in render(synthetic_data, paper_dir, tmp_path)


def test_unknown_claim_kind_names_the_allowed_ones(synthetic_data, paper_dir, tmp_path):
    from cpreplicate.analysis.claims import Published
    from cpreplicate.analysis.verdict import CHECK_KINDS

    pub = yaml.safe_load((paper_dir / "published.yaml").read_text())
    pub["claims"][0]["kind"] = "vibes"
    (paper_dir / "published.yaml").write_text(yaml.safe_dump(pub))
    with pytest.raises(BadInput, match=r"claim baseline-mean: kind: 'vibes' is not allowed; allowed: 'single-run', "
                                       r"'population', 'arithmetic', 'external' or 'hardware'$"):
        render(synthetic_data, paper_dir, tmp_path)
    pub["claims"][0]["kind"] = "single-run"
    pub["claims"][0]["check"] = "mean_in_ci"
    (paper_dir / "published.yaml").write_text(yaml.safe_dump(pub))
    with pytest.raises(BadInput, match=r"check: 'mean_in_ci' is not allowed; allowed: 'trial_mean', .*'arithmetic'$"):
        render(synthetic_data, paper_dir, tmp_path)
    published = Published.model_validate(PUBLISHED)  # the committed file passes the schema
    # every single-run claim is judged by a single-run check
    for c in published.claims:
        assert c.kind in CHECK_KINDS[c.check], c.id


def test_task_numbers_come_from_cartpole_only():
    """No literal 200, 195 or (Gym's window) 100 in the data/report code or the fixtures;
    a percentage's * 100 is not the window."""
    import io
    import tokenize

    files = [REPO / "cpreplicate" / f"{m}.py" for m in
             ("stages/report", "stages/figures/__init__", "stages/figures/panels", "stages/evaluate", "analysis/stats",
              "dataio/rundata", "dataio/rundirs")] + [REPO / "tests" / "conftest.py"]
    files += sorted((REPO / "cpreplicate" / "dataio" / "formats").glob("*.py"))
    # the analysis layer but study.py, whose bootstrap percentiles are in percent (100 - q)
    files += sorted(p for p in (REPO / "cpreplicate" / "analysis").glob("*.py") if p.name != "study.py")
    for path in files:
        toks = list(tokenize.generate_tokens(io.StringIO(path.read_text()).readline))
        for prev, tok in zip([None] + toks, toks):
            if tok.type != tokenize.NUMBER:
                continue
            value = float(tok.string.replace("_", ""))
            if value in (195.0, 200.0, 99.0) or (value == 100.0 and not (prev and prev.string == "*")):
                raise AssertionError(f"{path.name}:{tok.start[0]}: literal {tok.string}")


def test_published_constants_are_cartpoles():
    from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS, SOLVE_THRESHOLD

    c = PUBLISHED["constants"]
    assert (c["episode_cap"]["value"], c["gym_threshold"]["value"], c["gym_trials"]["value"]) == (
        MAX_STEPS, SOLVE_THRESHOLD, GYM_WINDOW)


def test_modes_and_median_rule_are_defined_once():
    from cpreplicate.stages import evaluate, figures, report
    from cpreplicate.dataio import formats, rundata

    assert evaluate.MODES is formats.EVAL_MODES and not hasattr(report, "EVAL_MODES")
    assert figures.representative_seed is rundata.representative_seed is report.representative_seed
    assert rundata.REPRESENTATIVE_RULE in figures.figure_catalog()[0]["caption"]


def _write_synthetic_scores(data: Path) -> dict:
    from cpreplicate.analysis import study
    from cpreplicate.analysis.loading import load_published
    from study_synth import DEFAULT, cell
    from study_synth import study as make_study

    st = make_study(default=cell("default", DEFAULT, 6000, swept=True),
                    raw=cell("raw", {**DEFAULT, "normalize_returns": False}, 600))
    scores = study.score_study(st, load_published(REPO / "paper" / "published.yaml"), None, resamples=20)
    study.write_scores(data / "sensitivity" / "scores.json", scores)
    return scores


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_sensitivity_section_from_scores(synthetic_data, paper_dir, tmp_path):
    from cpreplicate.analysis import study
    from cpreplicate.dataio.config import STOP_RULES

    md = render(synthetic_data, paper_dir, tmp_path)
    assert "## Which choices explain the paper" in md and "The sensitivity study was not run" in md
    scores = _write_synthetic_scores(synthetic_data)
    md = render(synthetic_data, paper_dir, tmp_path)
    assert "was not run" not in md.split("## Which choices explain the paper")[1].split("\n### ")[0]
    assert study.explain_paragraph(scores) in md
    tables = pipe_tables(md)
    top = tables["Most consistent cells"]
    assert [r[0] for r in top[1:]] == ["default", "raw"]  # the cell stopping near the paper ranks first
    assert top[0][7:] == list(study.CLAIMS)
    assert top[1][top[0].index("gamma1-fastest")] == "CF" and top[2][top[0].index("gamma1-fastest")] == "-"
    per_rule = tables["Score per stop rule"]
    assert per_rule[0][1:] == list(STOP_RULES) and len(per_rule) == 3
    assert "normalize_returns" in md  # the hinge on one choice is named


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex not installed")
def test_latex_compiles_with_the_sensitivity_section(synthetic_data, paper_dir, tmp_path):
    _write_synthetic_scores(synthetic_data)
    render_figures(synthetic_data, paper_dir / "figures", allow_partial=True)
    render_report(synthetic_data, paper_dir, None, allow_partial=True)
    tex = (paper_dir / "report.tex").read_text()
    assert "Which choices explain the paper" in tex and "sensitivity.pdf" in tex
    r = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "report.tex"],
                       cwd=paper_dir, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-3000:]


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_section_42_table_and_verdicts_from_the_leader_stage(make_data, paper_dir, tmp_path):
    from conftest import leader_curve, write_leader_config

    data = make_data("leader", seeds=tuple(range(10)))  # REINFORCE gamma 1 solves after 43-181 episodes, 2 censored
    md = render(data, paper_dir, tmp_path)
    assert "The leader stage was not run" in md
    assert verdicts_of(md)["episode-share-leader"] == "not tested"  # its data are absent
    # the leaderboard DQN never meets Gym's rule (400 10-step episodes); the reference loop does, fast
    write_leader_config(data, "leaderboard", {s: leader_curve(None, 400) for s in range(10)},
                        {s: 30.0 for s in range(10)}, budget=50_000)
    write_leader_config(data, "reference", {s: leader_curve(50 + 10 * s) for s in range(3)},
                        {s: 100.0 + s for s in range(3)}, budget=300)
    md = render(data, paper_dir, tmp_path)
    rows = {r[0]: r for r in pipe_tables(md)["Section 4.2: the leading algorithm on this machine"][1:]}
    assert set(rows) == {"leaderboard", "reference"}
    assert rows["leaderboard"][4].startswith("0/10 [") and rows["leaderboard"][5].startswith("unsolved")
    assert rows["reference"][4].startswith("3/3 [") and rows["reference"][7] != "not run"
    v, ev = verdicts_of(md), evidence_of(md)
    assert ev["leaderboard-episodes"].startswith("0 of 10 leaderboard DQN runs meet Gym's rule within 50,000 steps")
    assert v["leaderboard-episodes"] == "undetermined"  # no run learned: nothing to place the paper's run among
    assert detect_of(md)["leaderboard-episodes"].startswith("nothing: no run learned")
    assert v["episode-share-leader"] == "contradicted"  # censored at 301 episodes: far above 5% of 43-181
    # two machines' times: untestable as stated; here REINFORCE 100-102 s against DQN unsolved after
    # 30 s, and the censored DQN could take any time above
    assert v["time-share-vs-leader"] == "untestable as stated"
    assert "the same comparison on this machine: undetermined" in evidence_of(md, "Sensitivity to the threshold")["time-share-vs-leader"]
    assert v["leaderboard-minutes"] in ("consistent", "contradicted")


def test_an_evaluation_of_an_older_run_is_refused(paper_dir, tmp_path, monkeypatch):
    """Issue 19: train gamma 0.9, evaluate, retrain with other settings, report: exit 0 with
    the old policies' evaluation beside the new run. Now one line, exit 2."""
    from typer.testing import CliRunner

    from cpreplicate.cli import app
    from conftest import assert_usage_error

    monkeypatch.chdir(tmp_path)

    def run(*a: str):
        return CliRunner().invoke(app, list(a))

    train = ("train", "--gamma", "0.9", "--seeds", "0,1", "--max-episodes", "3", "--workers", "1")
    assert run(*train).exit_code == 0
    assert run("evaluate", "--gamma", "0.9", "--trials", "2").exit_code == 0
    ev = json.loads(Path("data/eval/gamma-0.9.json").read_text())
    assert re.fullmatch(r"[0-9a-f]{64}", ev["train_run"])
    r = run("report", "--paper-dir", str(paper_dir), "--allow-partial")
    assert r.exit_code == 0, r.output
    assert run(*train, "--optimizer", "sgd", "--lr", "0.001").exit_code == 0  # same seeds and stops, new policies
    before = {p: p.read_bytes() for p in paper_dir.glob("report.*")}
    assert_usage_error(run("report", "--paper-dir", str(paper_dir), "--allow-partial"), "gamma-0.9.json",
                       "evaluation of an older run; rerun evaluate")
    assert {p: p.read_bytes() for p in paper_dir.glob("report.*")} == before
    assert run("evaluate", "--gamma", "0.9", "--trials", "2").exit_code == 0
    assert run("report", "--paper-dir", str(paper_dir), "--allow-partial").exit_code == 0


def test_metrics_are_the_reports_own_numbers(synthetic_data, paper_dir):
    """paper/metrics/: a file per gamma with a run (solved share, median episodes, evaluation
    mean) and the tally of the words the report gave, each as the report counts them."""
    import json

    from cpreplicate.dataio.rundata import RunData, run_metrics

    render_report(synthetic_data, paper_dir, None, allow_partial=True)
    run = RunData(synthetic_data)
    out = paper_dir / "metrics"
    assert sorted(p.name for p in out.iterdir()) == sorted([*(f"gamma-{g!r}.json" for g in run.gammas()), "tally.json"])
    for g in run.gammas():
        got = json.loads((out / f"gamma-{g!r}.json").read_text())
        assert got == run_metrics(run.summary(g), run.evaluation(g)) and set(got) == {"solved", "median_ep", "return"}
    tally = json.loads((out / "tally.json").read_text())
    from collections import Counter

    from cpreplicate.dataio.formats import Label

    words = Counter(verdicts_of((paper_dir / "report.md").read_text()).values())
    assert tally == {Label(w).name.lower(): n for w, n in words.items()}


def test_metrics_cover_only_the_gammas_reported_on(synthetic_data, paper_dir):
    """report --gammas 1.0: paper/metrics/ holds gamma 1.0's numbers and no other gamma's,
    as the report itself covers only gamma 1.0 (the tree has 1.0, 0.5 and 0.1)."""
    render_report(synthetic_data, paper_dir, None, gammas=[1.0], allow_partial=True)
    assert sorted(p.name for p in (paper_dir / "metrics").iterdir()) == ["gamma-1.0.json", "tally.json"]


def test_a_claim_subsection_shows_further_tables(synthetic_data, paper_dir, tmp_path):
    """A claim row's `tables` (e.g. an IQM or probability-of-improvement table a later check
    adds) appear in that claim's subsection, in Markdown and in LaTeX; empty, nothing shows."""
    from cpreplicate.stages.report import _environments

    ctx = build_context(synthetic_data, Params(), paper_dir / "published.yaml", paper_dir / "figures", paper_dir=paper_dir)
    md_env, tex_env = _environments(paper_dir / "templates")
    plain = md_env.get_template("report.md.j2").render(**ctx)
    target = ctx["claims"][1]
    target["tables"] = [{"title": "Aggregate scores", "caption": "IQM & co.", "header": ["method", "IQM"],
                         "rows": [["REINFORCE", "199.5 [198.0, 200.0]"], ["physics", "193.2"]]}]
    md = md_env.get_template("report.md.j2").render(**ctx)
    assert "Aggregate scores" not in plain
    body = claim_sections(md)[target["id"]]["body"]
    assert "*Aggregate scores.* IQM & co." in body
    rows = pipe_tables("### x\n" + body.split("*Aggregate scores.*", 1)[1])["x"]
    assert rows == [["method", "IQM"], ["REINFORCE", "199.5 [198.0, 200.0]"], ["physics", "193.2"]]
    tex = tex_env.get_template("report.tex.j2").render(**ctx)
    sub = tex.split(r"\label{claim:" + target["id"] + "}", 1)[1].split(r"\subsection{", 1)[0]
    assert r"\caption*{Aggregate scores. IQM \& co.}" in sub and r"\cell{REINFORCE} & \cell{199.5 [198.0, 200.0]}" in sub
    if shutil.which("pdflatex"):
        (paper_dir / "report.tex").write_text(tex)
        r = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "report.tex"],
                           cwd=paper_dir, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout[-3000:]
