"""The README states what committed files show."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _table(text: str, header: str) -> list[str]:
    lines = text.splitlines()
    start = lines.index(header)
    out = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        out.append(line)
    return out


def test_readme_speed_table_is_the_committed_benchmark_result():
    results = (ROOT / "benchmarks" / "results.md").read_text()
    header = "| run | learner-steps/s | ratio to reference |"
    table = _table(results, header)
    assert len(table) > 3
    assert _table((ROOT / "README.md").read_text(), header) == table


def test_readme_variant_command_does_not_touch_committed_results():
    readme = (ROOT / "README.md").read_text()
    for line in readme.splitlines():
        if "dvc exp run" in line:
            assert "--temp" in line or "--queue" in line, line


def test_readme_states_the_sensitivity_studys_conclusion_from_its_data():
    """The README's paragraph on which choices explain the paper is the one the committed
    scores.json gives (study.explain_paragraph), word for word (line breaks aside)."""
    import json

    from cpreplicate.analysis.study import explain_paragraph

    scores = json.loads((ROOT / "data" / "sensitivity" / "scores.json").read_text())
    paragraph = " ".join(explain_paragraph(scores).split())
    assert paragraph in " ".join((ROOT / "README.md").read_text().split())
