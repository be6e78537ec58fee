# `dvc repro` regenerates every result from params.yaml and the code.
# Each stage lists the code it runs (the CLI wrapper included) and the params it reads.
# Every output is `cache: false`: git carries the results, so a fresh clone's `dvc status`
# is clean and a variant (`dvc exp run -S ...`) reruns only the stages it touches. Wall
# times (timing.json, wall.csv) are in .dvcignore: they differ between identical runs and
# must not change a hash.
stages:
  baseline:
    foreach: ${baseline.controllers}
    do:
      cmd: cpreplicate baseline --controller ${item}
      deps:
        - cpreplicate/__main__.py
        - cpreplicate/cli.py
        - cpreplicate/config.py
        - cpreplicate/errors.py
        - cpreplicate/files.py
        - cpreplicate/cartpole.py
        - cpreplicate/formats.py
        - cpreplicate/physics.py
        - cpreplicate/controllers.py
        - cpreplicate/baseline.py
        - cpreplicate/stats.py
        - cpreplicate/episodes.py
      params:
        - baseline.trials
        - baseline.seed
      outs:
        - data/baseline/${item}/metrics.json:
            cache: false
        - data/baseline/${item}/returns.csv:
            cache: false

  train:
    foreach: ${train.gammas}
    do:
      cmd: cpreplicate train --gamma ${item}
      deps:
        - cpreplicate/__main__.py
        - cpreplicate/cli.py
        - cpreplicate/config.py
        - cpreplicate/errors.py
        - cpreplicate/files.py
        - cpreplicate/cartpole.py
        - cpreplicate/formats.py
        - cpreplicate/physics.py
        - cpreplicate/signals.py
        - cpreplicate/backprop.py
        - cpreplicate/compiled.py
        - cpreplicate/reinforce.py
        - cpreplicate/executors.py
        - cpreplicate/torchfile.py
      params:
        - train.seeds
        - train.gamma1_seeds
        - train.optimizer
        - train.lr
        - train.normalize_returns
        - train.discount_weights
        - train.dropout
        - train.max_episodes
        - train.stop
        - train.threads
        - train.backend
        - train.dtype
      outs:
        - data/train/gamma-${item}:
            cache: false

  evaluate:
    foreach: ${train.gammas}
    do:
      cmd: cpreplicate evaluate --gamma ${item}
      deps:
        - cpreplicate/__main__.py
        - cpreplicate/cli.py
        - cpreplicate/config.py
        - cpreplicate/errors.py
        - cpreplicate/files.py
        - cpreplicate/cartpole.py
        - cpreplicate/formats.py
        - cpreplicate/physics.py
        - cpreplicate/backprop.py
        - cpreplicate/compiled.py
        - cpreplicate/stats.py
        - cpreplicate/rundata.py
        - cpreplicate/evaluate.py
        - cpreplicate/episodes.py
        - cpreplicate/policy.py
        - cpreplicate/trials.py
        - data/train/gamma-${item}
      params:
        - evaluate.trials
        - evaluate.mode
        - evaluate.seed
      outs:
        - data/eval/gamma-${item}.json:
            cache: false

  # The fresh seed set (report.fresh_seeds; issue 21, item 7): the same training, on seeds
  # disjoint from train.seeds at every gamma, so each population verdict can be recomputed on
  # seeds it has not seen. A learner does not depend on its batch-mates, so the first set's
  # results are the same whether or not these train.
  train-fresh:
    foreach: ${train.gammas}
    do:
      cmd: cpreplicate train --gamma ${item} --seed-set fresh
      deps:
        - cpreplicate/__main__.py
        - cpreplicate/cli.py
        - cpreplicate/config.py
        - cpreplicate/errors.py
        - cpreplicate/files.py
        - cpreplicate/cartpole.py
        - cpreplicate/formats.py
        - cpreplicate/physics.py
        - cpreplicate/signals.py
        - cpreplicate/backprop.py
        - cpreplicate/compiled.py
        - cpreplicate/reinforce.py
        - cpreplicate/executors.py
        - cpreplicate/torchfile.py
      params:
        - train.seeds
        - report.fresh_seeds
        - report.fresh_gamma1_seeds
        - train.gamma1_seeds
        - train.optimizer
        - train.lr
        - train.normalize_returns
        - train.discount_weights
        - train.dropout
        - train.max_episodes
        - train.stop
        - train.threads
        - train.backend
        - train.dtype
      outs:
        - data/fresh/train/gamma-${item}:
            cache: false

  evaluate-fresh:
    foreach: ${train.gammas}
    do:
      cmd: cpreplicate evaluate --train-dir data/fresh/train/gamma-${item} --out data/fresh/eval/gamma-${item}.json
      deps:
        - cpreplicate/__main__.py
        - cpreplicate/cli.py
        - cpreplicate/config.py
        - cpreplicate/errors.py
        - cpreplicate/files.py
        - cpreplicate/cartpole.py
        - cpreplicate/formats.py
        - cpreplicate/physics.py
        - cpreplicate/backprop.py
        - cpreplicate/compiled.py
        - cpreplicate/stats.py
        - cpreplicate/rundata.py
        - cpreplicate/evaluate.py
        - cpreplicate/episodes.py
        - cpreplicate/policy.py
        - cpreplicate/trials.py
        - data/fresh/train/gamma-${item}
      params:
        - evaluate.trials
        - evaluate.mode
        - evaluate.seed
      outs:
        - data/fresh/eval/gamma-${item}.json:
            cache: false

  leader:
    cmd: cpreplicate leader
    deps:
      - cpreplicate/__main__.py
      - cpreplicate/cli.py
      - cpreplicate/config.py
      - cpreplicate/errors.py
      - cpreplicate/files.py
      - cpreplicate/cartpole.py
      - cpreplicate/formats.py
      - cpreplicate/physics.py
      - cpreplicate/signals.py
      - cpreplicate/backprop.py
      - cpreplicate/compiled.py
      - cpreplicate/executors.py
      - cpreplicate/reinforce.py
      - cpreplicate/torchfile.py
      - cpreplicate/stats.py
      - cpreplicate/reference.py
      - cpreplicate/leaderdata.py
      - cpreplicate/leader.py
      - cpreplicate/episodes.py
      - cpreplicate/policy.py
      - cpreplicate/trials.py
    params:
      - leader
      - train.seeds
      - train.lr
      - evaluate.trials
      - evaluate.seed
    outs:
      - data/leader:
          cache: false

  # One stage for the whole grid, not one per cell: its learners train in one batch across
  # cells and gammas (benchmarks/results.md: 100 learners in a batch run 2.2 times the
  # per-learner speed of 10), and the best cell at gamma = 1, which the second round sweeps,
  # is only known once every cell has run. An interrupted study resumes from its work in
  # data/.sensitivity.ckpt, round by round and episode by episode.
  sensitivity:
    cmd: cpreplicate sensitivity
    deps:
      - cpreplicate/__main__.py
      - cpreplicate/cli.py
      - cpreplicate/config.py
      - cpreplicate/errors.py
      - cpreplicate/files.py
      - cpreplicate/cartpole.py
      - cpreplicate/formats.py
      - cpreplicate/physics.py
      - cpreplicate/signals.py
      - cpreplicate/backprop.py
      - cpreplicate/compiled.py
      - cpreplicate/reinforce.py
      - cpreplicate/executors.py
      - cpreplicate/torchfile.py
      - cpreplicate/stats.py
      - cpreplicate/rundata.py
      - cpreplicate/analysis/__init__.py
      - cpreplicate/analysis/verdict.py
      - cpreplicate/analysis/prose.py
      - cpreplicate/analysis/checks.py
      - cpreplicate/analysis/single_run.py
      - cpreplicate/analysis/comparisons.py
      - cpreplicate/analysis/claims.py
      - cpreplicate/analysis/loading.py
      - cpreplicate/analysis/study.py
      - cpreplicate/sensitivity.py
      - cpreplicate/episodes.py
      - cpreplicate/policy.py
      - cpreplicate/trials.py
      - paper/published.yaml
      - paper/reference_timing.json
    params:
      - sensitivity
      - train.gammas
      - train.optimizer
      - train.lr
      - train.normalize_returns
      - train.discount_weights
      - train.dropout
      - train.threads
      - train.backend
      - train.dtype
      - evaluate.trials
      - evaluate.seed
      - report.confidence
      - report.reference_timing
      - report.published
    outs:
      - data/sensitivity/runs:
          cache: false
      - data/sensitivity/pilot.json:
          cache: false
      - data/sensitivity/evals.json:
          cache: false
      - data/sensitivity/scores.json:
          cache: false

  figures:
    cmd: cpreplicate figures
    deps:
      - cpreplicate/__main__.py
      - cpreplicate/cli.py
      - cpreplicate/config.py
      - cpreplicate/errors.py
      - cpreplicate/files.py
      - cpreplicate/cartpole.py
      - cpreplicate/formats.py
      - cpreplicate/stats.py
      - cpreplicate/rundata.py
      - cpreplicate/leaderdata.py
      - cpreplicate/analysis/__init__.py
      - cpreplicate/analysis/verdict.py
      - cpreplicate/analysis/claims.py
      - cpreplicate/analysis/loading.py
      - cpreplicate/figures.py
      - paper/published.yaml
      - data/train
      - data/eval
      - data/baseline
      - data/leader
      - data/sensitivity/scores.json
    params:
      - train.gammas
      - baseline.controllers
      - leader.configs
      - leader.reference_seeds
      - report.published
      - figures.window
    outs:
      - paper/figures:
          cache: false
      - data/plots:
          cache: false

  report:
    cmd: cpreplicate report
    deps:
      - cpreplicate/__main__.py
      - cpreplicate/cli.py
      - cpreplicate/config.py
      - cpreplicate/errors.py
      - cpreplicate/files.py
      - cpreplicate/cartpole.py
      - cpreplicate/formats.py
      - cpreplicate/stats.py
      - cpreplicate/rundata.py
      - cpreplicate/leaderdata.py
      - cpreplicate/analysis/__init__.py
      - cpreplicate/analysis/verdict.py
      - cpreplicate/analysis/prose.py
      - cpreplicate/analysis/checks.py
      - cpreplicate/analysis/single_run.py
      - cpreplicate/analysis/comparisons.py
      - cpreplicate/analysis/claims.py
      - cpreplicate/analysis/gather.py
      - cpreplicate/analysis/seeds.py
      - cpreplicate/analysis/stability.py
      - cpreplicate/analysis/tables.py
      - cpreplicate/analysis/provenance.py
      - cpreplicate/analysis/loading.py
      - cpreplicate/analysis/study.py
      - cpreplicate/report.py
      - cpreplicate/fingerprints.json
      - paper/published.yaml
      - paper/errata.yaml
      - paper/reference_timing.json
      - paper/templates
      - paper/figures
      - data/train
      - data/eval
      - data/baseline
      - data/leader
      - data/sensitivity/scores.json
      - data/fresh
    params:
      - train
      - evaluate
      - report
    outs:
      - paper/report.md:
          cache: false
      - paper/report.tex:
          cache: false
      # the per-seed tables (the report's Appendix A points there)
      - paper/seeds.md:
          cache: false
      - paper/seeds.tex:
          cache: false
    # a small file per gamma and the verdict tally: `dvc metrics show` fits 120 columns
    metrics:
      - paper/metrics:
          cache: false

# `dvc plots show` (offline: .dvc/config points it at .dvc/plots/offline.html, which carries
# Vega itself) overlays the gammas; paper/figures/ has the same curves as PNG and PDF.
plots:
  - learning-curves:
      title: "REINFORCE: episode length, median over seeds of the moving average"
      x: episode
      x_label: episode
      y_label: steps
      y:
        data/plots/gamma-1.0.csv: median_sma
        data/plots/gamma-0.99.csv: median_sma
        data/plots/gamma-0.95.csv: median_sma
        data/plots/gamma-0.9.csv: median_sma
        data/plots/gamma-0.75.csv: median_sma
        data/plots/gamma-0.5.csv: median_sma
        data/plots/gamma-0.25.csv: median_sma
        data/plots/gamma-0.1.csv: median_sma
  - solved-by-episode:
      title: "Share of seeds that met Gym's rule, by episodes trained"
      x: episode
      x_label: episodes trained
      y_label: share of seeds
      y:
        data/plots/solved.csv: [gamma-1.0, gamma-0.99, gamma-0.95, gamma-0.9, gamma-0.75, gamma-0.5, gamma-0.25, gamma-0.1]
