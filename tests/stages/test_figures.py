"""Figures: which files, byte-identical re-renders, the representative seed."""

from __future__ import annotations

import json

import numpy as np

import pytest

from cpreplicate.errors import BadInput
from cpreplicate.dataio.rundata import RunData
from cpreplicate.stages.figures import figure_catalog, moving_average, render_figures, representative_seed


@pytest.mark.slow
def test_render_twice_is_bit_identical(synthetic_data, tmp_path):
    a = render_figures(synthetic_data, tmp_path / "a", window=10, plots_dir=tmp_path / "a-plots", allow_partial=True)
    b = render_figures(synthetic_data, tmp_path / "b", window=10, plots_dir=tmp_path / "b-plots", allow_partial=True)
    csvs = [p for p in a if p.suffix == ".csv"]
    assert a[-1].name == b[-1].name == "manifest.json" and a[-1].read_bytes() == b[-1].read_bytes()
    a = [p for p in a if p.suffix not in (".csv", ".json")]
    b = [p for p in b if p.suffix not in (".csv", ".json")]
    names = sorted(p.name for p in a)
    # the DVC plots data: one all-seeds learning curve per gamma, and the solved shares
    gammas = RunData(synthetic_data).gammas()
    assert sorted(p.name for p in csvs) == sorted({f"gamma-{g!r}.csv" for g in gammas} | {"solved.csv"})
    header, first = csvs[0].read_text().splitlines()[:2]
    assert header == "episode,median_sma,q25_sma,q75_sma" and first.startswith("10,")  # every 10th episode
    solved = (tmp_path / "a-plots" / "solved.csv").read_text().splitlines()
    assert solved[0] == "episode," + ",".join(f"gamma-{g!r}" for g in gammas) and solved[1].startswith("0,")
    expected = sorted(f"{f['name']}.{ext}" for f in figure_catalog() if f["name"] not in ("algorithms", "sensitivity") for ext in ("png", "pdf"))
    assert names == expected  # the fixture has high and low gammas, summaries and baselines (no data/leader)
    assert [p.name for p in a] == [p.name for p in b]
    for pa, pb in zip(a, b):
        assert pa.is_file() and pa.stat().st_size > 1000
        assert pa.read_bytes() == pb.read_bytes(), pa.name
    pdf = (tmp_path / "a" / "figure4.pdf").read_bytes()
    assert b"CreationDate" not in pdf and b"ModDate" not in pdf
    png = (tmp_path / "a" / "figure4.png").read_bytes()
    assert png.startswith(b"\x89PNG") and b"matplotlib" not in png.lower()


@pytest.mark.slow
def test_gamma_selection_and_missing_gamma(make_data, tmp_path):
    data = make_data(learn_at={1.0: 40, 0.99: 50})
    out = render_figures(data, tmp_path / "figs", gammas=[1.0], allow_partial=True)
    names = {p.name for p in out}
    assert "figure4.png" in names and "figure5.png" not in names
    with pytest.raises(BadInput, match="gamma-0.25"):
        render_figures(data, tmp_path / "figs", gammas=[0.25], allow_partial=True)


def test_missing_data_dir_names_the_path(tmp_path):
    with pytest.raises(BadInput, match="nowhere"):
        render_figures(tmp_path / "nowhere", tmp_path / "figs", allow_partial=True)


def test_representative_seed_is_the_median():
    # sorted by episodes to solve: seed 2 (40), seed 0 (55), seed 1 (70)
    assert representative_seed({0: 55, 1: 70, 2: 40}) == 0
    # unsolved counts as +inf: 3 (10), 1 (20), 0 (inf), 2 (inf) -> lower median is seed 1
    assert representative_seed({"0": None, "1": 20, "2": None, "3": 10}) == 1
    # ties are ordered by seed; an even count takes the lower median
    assert representative_seed({5: 30, 4: 30, 9: 30}) == 5
    assert representative_seed({4: 30, 5: 30}) == 4
    # a seed with a curve but no summary entry counts as unsolved
    assert representative_seed({0: 10}, seeds=[0, 1, 2]) == 1


def test_representative_seed_in_fixture_matches_summary(synthetic_data):
    summary = json.loads((synthetic_data / "train" / "gamma-1.0" / "summary.json").read_text())
    solved = {int(k): v["solved_gym"] for k, v in summary["seeds"].items()}
    order = sorted(solved, key=lambda s: (solved[s], s))
    assert representative_seed(solved) == order[1]


def test_moving_average():
    assert list(moving_average([10, 20, 30, 40], 2)) == [10, 15, 25, 35]


@pytest.mark.slow
def test_manifest_lists_what_was_written_and_why_not(make_data, tmp_path):
    from cpreplicate.dataio import formats as F

    data = make_data(learn_at={1.0: 40, 0.99: 50}, diverged={0.99: [2]})
    out = render_figures(data, tmp_path / "figs", allow_partial=True)
    manifest = F.load(F.FigureManifest, tmp_path / "figs" / "manifest.json")
    catalog = {f["name"]: f for f in figure_catalog()}
    names = [f.name for f in manifest.figures]
    assert names == ["figure4", "figure4-all-seeds", "episodes-to-solve", "performance-profile", "km-episodes",
                     "baseline-returns"]
    assert {p.name for p in out} >= {f"{n}.{ext}" for n in names for ext in ("png", "pdf")}
    for f in manifest.figures:
        assert (f.title, f.caption) == (catalog[f.name]["title"], catalog[f.name]["caption"])
        assert 0 < f.width_fraction <= 1
    assert {s.name: s.reason for s in manifest.not_rendered} == {
        "figure5": "no gamma < 0.5 with learning curves", "figure5-all-seeds": "no gamma < 0.5 with learning curves",
        "algorithms": "no leader runs (data/leader/<config>/)"}


@pytest.mark.slow
def test_sensitivity_heat_map_from_scores(synthetic_data, tmp_path):
    """Drawn from data/sensitivity/scores.json when present, byte-identical twice; absent: not in the manifest."""
    from conftest import REPO
    from cpreplicate.analysis import study
    from cpreplicate.analysis.loading import load_published
    from study_synth import DEFAULT, cell
    from study_synth import study as make_study

    out = render_figures(synthetic_data, tmp_path / "none", allow_partial=True)
    manifest = json.loads(out[-1].read_text())
    assert "sensitivity" not in [f["name"] for f in manifest["figures"] + manifest["not_rendered"]]
    st = make_study(default=cell("default", DEFAULT, 6000, swept=True), raw=cell("raw", {**DEFAULT, "lr": 1e-3}, 600))
    scores = study.score_study(st, load_published(REPO / "paper" / "published.yaml"), None, resamples=20)
    study.write_scores(synthetic_data / "sensitivity" / "scores.json", scores)
    a = render_figures(synthetic_data, tmp_path / "a", allow_partial=True)
    render_figures(synthetic_data, tmp_path / "b", allow_partial=True)
    names = [f["name"] for f in json.loads(a[-1].read_text())["figures"]]
    assert names[-1] == "sensitivity"
    for ext in ("png", "pdf"):
        pa, pb = tmp_path / "a" / f"sensitivity.{ext}", tmp_path / "b" / f"sensitivity.{ext}"
        assert pa.stat().st_size > 1000 and pa.read_bytes() == pb.read_bytes()


# --- what a reader of the paper needs to see (issue 22) ------------------------------------
def _lines_at(ax, y: float) -> list:
    return [ln for ln in ax.get_lines() if len(set(ln.get_ydata())) == 1 and float(ln.get_ydata()[0]) == y]


def _points(ax) -> list[tuple[float, float]]:
    return [tuple(map(float, xy)) for c in ax.collections for xy in c.get_offsets()]


def test_learning_curve_panels_share_axes_and_mark_195_and_the_solve(synthetic_data):
    import matplotlib.pyplot as plt

    from cpreplicate.stages.figures import _band_panels, _curve_panels
    from cpreplicate.stages.figures.panels import solve_episode

    run = RunData(synthetic_data)
    for draw in (_curve_panels, _band_panels):
        fig = draw(run, [1.0, 0.5, 0.1], 10, 200, "t")
        axes = fig.get_axes()
        assert len(axes) == 3
        assert all(a.get_shared_x_axes().joined(axes[0], a) and a.get_shared_y_axes().joined(axes[0], a) for a in axes)
        assert all(_lines_at(a, 195.0) for a in axes)  # Gym's threshold in every panel
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert any("Gym's rule" in lab for lab in labels) and any("195" in lab for lab in labels)
        plt.close(fig)
    # each solved seed's solve point, at the episode the rule is met (all-seeds panels)
    fig = _band_panels(run, [1.0], 10, 200, "t")
    want = sorted(e for e in (solve_episode(v) for v in run.summary(1.0).seeds.values()) if e is not None)
    assert want and sorted(x for x, y in _points(fig.get_axes()[0]) if y == 195.0) == want
    assert fig.get_axes()[0].get_xscale() == "log"  # 1 to the budget: decades
    plt.close(fig)


def test_all_seeds_bands_stop_at_the_last_solve(make_data):
    import matplotlib.pyplot as plt

    from cpreplicate.stages.figures import _band_panels
    from cpreplicate.stages.figures.panels import band_end, solve_episode

    run = RunData(make_data(learn_at={0.5: 150}, seeds=tuple(range(6))))  # the slowest seeds never solve in 300
    seeds = run.summary(0.5).seeds
    solved = {int(k): solve_episode(v) for k, v in seeds.items()}
    assert None in solved.values() and any(solved.values())
    end = band_end(run.curves(0.5), solved)
    assert end == max(v for v in solved.values() if v is not None) < 300
    assert band_end({0: np.ones(7), 1: np.ones(9)}, {0: None, 1: None}) == 9  # none solved: the longest
    fig = _band_panels(run, [0.5], 10, 200, "t")
    median = next(ln for ln in fig.get_axes()[0].get_lines() if ln.get_label() == "median over seeds")
    assert max(median.get_xdata()) == end  # not flat to the budget
    plt.close(fig)


def test_episodes_to_solve_is_log_and_marks_the_paper_from_published_yaml(synthetic_data):
    import matplotlib.pyplot as plt
    import yaml

    from conftest import REPO
    from cpreplicate.analysis.loading import load_published
    from cpreplicate.stages.figures import _solve_figure, published_runs

    raw = yaml.safe_load((REPO / "paper" / "published.yaml").read_text())
    claim = next(c for c in raw["claims"] if c["id"] == "reinforce-train-episodes")
    paper = published_runs(load_published(REPO / "paper" / "published.yaml"))
    assert paper == {float(claim["subject"]["gamma"]): (float(claim["value"]), claim["printed"])}
    fig = _solve_figure(RunData(synthetic_data), [1.0, 0.5, 0.1], paper)
    ax = fig.get_axes()[0]
    assert ax.get_yscale() == "log"
    assert any(y == float(claim["value"]) for _, y in _points(ax))  # the paper's run, plotted
    assert any(claim["printed"] in t.get_text() for t in ax.texts)
    plt.close(fig)


def test_baseline_histograms_cover_the_range_with_data(synthetic_data):
    import matplotlib.pyplot as plt

    from cpreplicate.stages.figures import _baseline_figure
    from cpreplicate.stages.figures.panels import baseline_bins

    bins = baseline_bins([np.array([150, 180, 200]), np.array([200])], 200)
    assert bins[0] == 149.5 and bins[-1] >= 200.5 and np.all(np.diff(bins) == 2)  # whole steps, 150 to the cap
    run = RunData(synthetic_data)  # the fixture's returns lie around 185, 199 and 200
    fig = _baseline_figure(run, ["paper", "pole-and-cart", "lqr"], 200, 195.0)
    axes = fig.get_axes()
    low = min(float(run.baseline(c).returns.min()) for c in ("paper", "pole-and-cart", "lqr"))
    assert all(a.get_xlim() == axes[0].get_xlim() for a in axes)
    assert low - 10 <= axes[0].get_xlim()[0] <= low and axes[0].get_xlim()[1] > 200
    plt.close(fig)


def test_the_algorithms_figure_names_both_reinforce_loops(make_data):
    import matplotlib.pyplot as plt

    from conftest import leader_curve, write_leader_config
    from cpreplicate.stages.figures import _algorithms_figure
    from cpreplicate.stages.figures.panels import ENGINE_LABEL, REFERENCE_LABEL
    from cpreplicate.dataio.rundata import read_leader

    data = make_data(learn_at={1.0: 40})
    write_leader_config(data, "reference", {s: leader_curve(50 + 10 * s) for s in range(2)}, {0: 5.0, 1: 6.0},
                        budget=300)
    write_leader_config(data, "leaderboard", {s: leader_curve(None, 40) for s in range(2)}, {0: 2.0, 1: 2.0},
                        budget=400)
    fig = _algorithms_figure(RunData(data), read_leader(data), 10, 200)
    ax_ep, ax_t = fig.get_axes()

    def names(ax) -> set[str]:
        return {ln.get_label().rsplit(" (", 1)[0] for ln in ax.get_lines()}

    assert {ENGINE_LABEL, REFERENCE_LABEL} <= names(ax_ep)  # both loops, each named, against episodes
    assert REFERENCE_LABEL in names(ax_t) and ENGINE_LABEL not in names(ax_t)  # only the timed loop
    assert "paper-style" in REFERENCE_LABEL and "engine" in ENGINE_LABEL
    plt.close(fig)


def test_performance_profile_is_the_share_above_tau_and_non_increasing():
    from cpreplicate.stages.figures import performance_profile, profile_band
    from cpreplicate.stages.figures.panels import PROFILE_TAUS
    from cpreplicate.analysis.stats import proportion_ci

    x = [9.0, 9.5, 150.0, 200.0, 200.0]
    assert list(performance_profile(x, [0, 9, 9.2, 149.9, 150, 199.9, 200])) == [1.0, 0.8, 0.8, 0.6, 0.4, 0.4, 0.0]
    rng = np.random.default_rng(5)
    scores = np.concatenate([rng.normal(9.4, 0.3, 6), np.minimum(200, rng.normal(195, 6, 14))])
    prof = performance_profile(scores, PROFILE_TAUS)
    assert np.all(np.diff(prof) <= 0) and prof[0] == 1.0 and prof[-1] == 0.0
    lo, hi = profile_band(scores, PROFILE_TAUS)
    assert np.all(lo <= prof) and np.all(prof <= hi) and np.all(np.diff(lo) <= 0) and np.all(np.diff(hi) <= 0)
    k = int(np.sum(scores > 100))
    i = int(np.searchsorted(PROFILE_TAUS, 100))
    assert (lo[i], hi[i]) == proportion_ci(k, 20)  # exact, not a bootstrap


def test_km_figure_draws_rundatas_survival(make_data):
    """The figure's curve is stats.km_survival of rundata.time_to_solve at every event time;
    unsolved seeds are censored at the budget, and the axis is logarithmic."""
    import matplotlib.pyplot as plt

    from cpreplicate.stages.figures import _gamma_colors, _km_figure, km_curves
    from cpreplicate.dataio.rundata import budget, time_to_solve
    from cpreplicate.analysis.stats import km_survival

    data = make_data(learn_at={1.0: 40, 0.5: 120, 0.1: None}, seeds=(0, 1, 2, 3, 4, 5), episodes=300)
    run = RunData(data)
    curves = km_curves(run, [1.0, 0.5, 0.1])
    for g, c in curves.items():
        tt = time_to_solve(run.summary(g))
        times, events = [v[0] for v in tt.values()], [v[1] for v in tt.values()]
        assert c["t"][0] == 0.0 and c["s"][0] == 1.0 and np.all(np.diff(c["s"]) <= 0)
        assert list(c["t"][1:]) == sorted({t for t, e in tt.values() if e})
        for t, s_, lo, hi in zip(c["t"], c["s"], c["lo"], c["hi"]):
            assert (s_, lo, hi) == pytest.approx(km_survival(times, events, t))
        assert list(c["censored"]) == [budget(run.summary(g))] * sum(not e for e in events)
    assert curves[0.1]["t"].tolist() == [0.0] and curves[0.1]["s"].tolist() == [1.0]  # nothing solved
    assert curves[1.0]["s"][-1] < 1.0
    fig = _km_figure(run, [1.0, 0.5, 0.1], _gamma_colors([1.0, 0.5, 0.1]), {})
    axes = fig.get_axes()
    assert len(axes) == 3 and all(ax.get_xscale() == "log" for ax in axes)
    # the step drawn in gamma = 1's panel ends at the budget on the curve's last value
    line = next(ln for ln in axes[0].get_lines() if ln.get_label() == "Kaplan-Meier, this γ")
    assert line.get_xdata()[-1] == float(curves[1.0]["end"]) and line.get_ydata()[-1] == curves[1.0]["s"][-1]
    assert list(line.get_ydata()[:-1]) == list(curves[1.0]["s"])
    plt.close(fig)


def test_profile_figure_one_panel_per_evaluated_gamma_and_skipped_without_evaluations(make_data, tmp_path):
    import matplotlib.pyplot as plt

    from cpreplicate.dataio import formats as F
    from cpreplicate.stages.figures import _gamma_colors, _profile_figure, performance_profile
    from cpreplicate.stages.figures.panels import PROFILE_TAUS

    data = make_data(learn_at={1.0: 40, 0.5: 60}, eval_means={0.5: 120.0})
    run = RunData(data)
    fig = _profile_figure(run, [1.0, 0.5], _gamma_colors([1.0, 0.5]))
    ax1, ax5 = fig.get_axes()
    own = next(ln for ln in ax5.get_lines() if ln.get_label() == "this γ")
    want = performance_profile(rundata_scores(run, 0.5), PROFILE_TAUS)
    assert np.array_equal(own.get_ydata(), want)
    assert any("for comparison" in ln.get_label() for ln in ax5.get_lines())  # gamma = 1 beside it
    assert not any("for comparison" in ln.get_label() for ln in ax1.get_lines())
    plt.close(fig)
    none = make_data("noeval", learn_at={1.0: 40}, eval_gammas=[])
    render_figures(none, tmp_path / "figs", allow_partial=True)
    manifest = F.load(F.FigureManifest, tmp_path / "figs" / "manifest.json")
    assert {s.name: s.reason for s in manifest.not_rendered}["performance-profile"] == "no evaluations (sample mode)"
    assert "km-episodes" in [f.name for f in manifest.figures]


def rundata_scores(run, g):
    from cpreplicate.dataio.rundata import eval_seed_means

    return eval_seed_means(run.evaluation(g), "sample")
