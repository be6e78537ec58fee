"""The README and docs/ state what committed files show."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
MAX_README_WORDS = 1_550


def _table(text: str, header: str) -> list[str]:
    lines = text.splitlines()
    start = lines.index(header)
    out = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        out.append(line)
    return out


def test_docs_speed_table_is_the_committed_benchmark_result():
    results = (ROOT / "benchmarks" / "results.md").read_text()
    header = "| run | learner-steps/s | ratio to reference |"
    table = _table(results, header)
    assert len(table) > 3
    assert _table((ROOT / "docs" / "speed.md").read_text(), header) == table


def test_readme_headline_numbers_are_in_the_committed_report():
    """Every number in the README's headline table appears in paper/report.md."""
    report = (ROOT / "paper" / "report.md").read_text()
    table = _table(README.read_text(), "| what | published | ours | verdict |")
    assert len(table) > 10
    number = r"\d+(?:,\d{3})*(?:\.\d+)?(?:e-\d+)?%?"
    # counts ("27 of 40", "3/20") stay whole, so that each count is checked as a count
    numbers = {n for row in table[2:] for n in re.findall(rf"\d+ of \d+|\d+/\d+|{number}", row)}
    missing = sorted(n for n in numbers if not re.search(rf"(?<![\d.]){re.escape(n)}(?![\d])", report))
    assert not missing, missing


def test_readme_variant_command_does_not_touch_committed_results():
    for path in [README, *DOCS]:
        for line in path.read_text().splitlines():
            if "dvc exp run" in line:
                assert "--temp" in line or "--queue" in line, (path.name, line)


def test_readme_states_the_sensitivity_studys_conclusion_from_its_data():
    """The README's paragraph on which choices explain the paper is the one the committed
    scores.json gives (study.explain_paragraph), word for word (line breaks aside)."""
    import json

    from cpreplicate.analysis.study import explain_paragraph

    scores = json.loads((ROOT / "data" / "sensitivity" / "scores.json").read_text())
    paragraph = " ".join(explain_paragraph(scores).split())
    assert paragraph in " ".join(README.read_text().split())


def test_readme_is_short():
    words = len(README.read_text().split())
    assert words <= MAX_README_WORDS, f"README.md has {words} words; move detail to docs/"


def test_readme_and_docs_cite_no_outside_paths_and_no_issue_numbers():
    for path in [README, *DOCS]:
        text = path.read_text()
        assert "../shared" not in text, path.name
        found = re.search(r"\bissues?\s+#?\d", text, re.IGNORECASE)
        assert found is None, (path.name, found.group(0) if found else "")


def test_readme_python_api_example_runs(tmp_path, monkeypatch, capsys):
    """The README's Python block, as a reader pastes it (in an empty directory)."""
    readme = (ROOT / "README.md").read_text()
    code = readme.split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    printed = capsys.readouterr().out
    assert "mean" in printed and (tmp_path / "run" / "seed-1" / "policy.pt").is_file()


def test_readme_tally_is_the_committed_reports():
    """The README's count of each verdict word is paper/metrics/tally.json's."""
    import json

    tally = json.loads((ROOT / "paper" / "metrics" / "tally.json").read_text())
    text = " ".join(README.read_text().split())
    m = re.search(r"Of (\d+) claims: (\d+) confirmed, (\d+) consistent, (\d+) contradicted, (\d+) undetermined"
                  r"(?:, (\d+) untestable as stated)?", text)
    assert m, "the README states the tally"
    said = dict(zip(("confirmed", "consistent", "contradicted", "undetermined", "untestable"),
                    (int(g or 0) for g in m.groups()[1:])))
    assert said == {k: tally.get(k, 0) for k in said}
    assert int(m.group(1)) == sum(tally.values())
