"""analysis.seeds: the per-gamma IQM and probability-of-improvement table."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as st

from cpreplicate.analysis.seeds import iqm_table, iqm_table_rows
from cpreplicate.dataio.rundata import RunData, eval_seed_means
from cpreplicate.analysis.stats import iqm_ci, probability_of_improvement, stratified_iqm_ci


def test_iqm_table_per_gamma_against_gamma_1_and_the_adjacent_one(make_data):
    data = make_data(learn_at={1.0: 40, 0.9: 50, 0.5: 60, 0.1: None}, seeds=(0, 1, 2, 3, 4),
                     eval_gammas=[1.0, 0.9, 0.5], eval_means={0.9: 150.0, 0.5: 100.0})
    run = RunData(data)
    rows = iqm_table(run, [0.5, 1.0, 0.1, 0.9])
    assert [r.gamma for r in rows] == [1.0, 0.9, 0.5, 0.1, None]  # highest first, then the pooled row
    one, nine, half, low, pooled = rows
    assert one.iqm == (200.0, 200.0, 200.0) and one.vs_reference is None and one.adjacent is None
    s9, s5 = eval_seed_means(run.evaluation(0.9), "sample"), eval_seed_means(run.evaluation(0.5), "sample")
    assert nine.n == 5 and nine.iqm == iqm_ci(s9) and nine.iqm[0] == pytest.approx(st.trim_mean(s9, 0.25))
    # every seed at 0.9 and 0.5 evaluates below every seed at 1.0: disjoint, P(X > X_1) = 0
    assert nine.vs_reference == (0.0, 0.0, 0.0) and half.vs_reference == (0.0, 0.0, 0.0)
    assert nine.adjacent == 1.0 and half.adjacent == 0.9
    assert half.vs_adjacent == probability_of_improvement(s5, s9) and half.vs_adjacent[0] == 0.0
    assert low.n == 0 and low.iqm is None and low.vs_adjacent is None  # 0.1 was not evaluated
    s1 = eval_seed_means(run.evaluation(1.0), "sample")
    assert pooled.n == 15 and pooled.iqm == stratified_iqm_ci([s1, s9, s5])
    cells = iqm_table_rows(rows)
    assert cells[0] == {"gamma": "1.0", "seeds": "5", "iqm": "200.00 [200.00, 200.00]", "vs_reference": "reference",
                        "adjacent": "", "vs_adjacent": "none higher"}
    assert cells[2]["vs_reference"] == "0.00 [0.00, 0.00]" and cells[2]["adjacent"] == "0.9"
    assert cells[3]["iqm"] == "not run" and cells[4]["gamma"].startswith("all") and cells[4]["vs_reference"] == "n/a"


def test_iqm_table_on_the_committed_data_matches_the_seed_scores():
    """The committed data/ (if present): gamma 1's IQM is the trimmed mean of its 40 evaluation means."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "data"
    if not (root / "eval" / "gamma-1.0.json").is_file():
        pytest.skip("no committed evaluations")
    run = RunData(root, gammas=[1.0, 0.99])
    rows = iqm_table(run, [1.0, 0.99], pooled=False)
    s1, s99 = (np.asarray(eval_seed_means(run.evaluation(g), "sample")) for g in (1.0, 0.99))
    assert rows[0].iqm[0] == pytest.approx(st.trim_mean(s1, 0.25))
    assert rows[1].vs_reference[0] == pytest.approx(np.mean((s99[:, None] > s1) + 0.5 * (s99[:, None] == s1)))
    assert rows[1].vs_reference == rows[1].vs_adjacent
