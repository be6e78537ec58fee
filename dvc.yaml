# `dvc repro` regenerates every result from params.yaml and the code.
# Each stage lists the code it runs (the CLI wrapper included) and the params it reads.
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
      params:
        - baseline.trials
        - baseline.seed
      metrics:
        - data/baseline/${item}/metrics.json:
            cache: false
      outs:
        - data/baseline/${item}/returns.csv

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
        - data/train/gamma-${item}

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
        - cpreplicate/controllers.py
        - cpreplicate/baseline.py
        - cpreplicate/signals.py
        - cpreplicate/backprop.py
        - cpreplicate/compiled.py
        - cpreplicate/reinforce.py
        - cpreplicate/executors.py
        - cpreplicate/stats.py
        - cpreplicate/rundata.py
        - cpreplicate/evaluate.py
        - data/train/gamma-${item}
      params:
        - evaluate.trials
        - evaluate.mode
        - evaluate.seed
      metrics:
        - data/eval/gamma-${item}.json:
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
      - cpreplicate/controllers.py
      - cpreplicate/baseline.py
      - cpreplicate/signals.py
      - cpreplicate/backprop.py
      - cpreplicate/compiled.py
      - cpreplicate/executors.py
      - cpreplicate/reinforce.py
      - cpreplicate/stats.py
      - cpreplicate/rundata.py
      - cpreplicate/evaluate.py
      - cpreplicate/reference.py
      - cpreplicate/leaderdata.py
      - cpreplicate/leader.py
    params:
      - leader
      - train.seeds
      - train.lr
      - evaluate.trials
      - evaluate.seed
    outs:
      - data/leader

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
      - cpreplicate/controllers.py
      - cpreplicate/baseline.py
      - cpreplicate/signals.py
      - cpreplicate/backprop.py
      - cpreplicate/compiled.py
      - cpreplicate/reinforce.py
      - cpreplicate/executors.py
      - cpreplicate/stats.py
      - cpreplicate/rundata.py
      - cpreplicate/leaderdata.py
      - cpreplicate/evaluate.py
      - cpreplicate/analysis/__init__.py
      - cpreplicate/analysis/verdict.py
      - cpreplicate/analysis/prose.py
      - cpreplicate/analysis/checks.py
      - cpreplicate/analysis/comparisons.py
      - cpreplicate/analysis/claims.py
      - cpreplicate/analysis/loading.py
      - cpreplicate/analysis/study.py
      - cpreplicate/sensitivity.py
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
      - data/sensitivity/runs
      - data/sensitivity/pilot.json:
          cache: false
      - data/sensitivity/evals.json
    metrics:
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
    plots:
      - data/plots:
          x: episode
          y: median_sma
          x_label: episode
          y_label: steps, median over seeds of the moving average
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
      - cpreplicate/analysis/comparisons.py
      - cpreplicate/analysis/claims.py
      - cpreplicate/analysis/gather.py
      - cpreplicate/analysis/seeds.py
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
    params:
      - train
      - evaluate
      - report
    outs:
      - paper/report.md:
          cache: false
      - paper/report.tex:
          cache: false
