# `dvc repro` regenerates every result from params.yaml and the code.
# Each stage lists the code it runs (the CLI wrapper included) and the params it reads.
stages:
  baseline:
    foreach: ${baseline.controllers}
    do:
      cmd: cpreplicate baseline --controller ${item}
      deps:
        - cpreplicate/cli.py
        - cpreplicate/config.py
        - cpreplicate/baseline.py
        - cpreplicate/controllers.py
        - cpreplicate/physics.py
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
        - cpreplicate/cli.py
        - cpreplicate/config.py
        - cpreplicate/reinforce.py
        - cpreplicate/backprop.py
        - cpreplicate/physics.py
      params:
        - train.seeds
        - train.optimizer
        - train.lr
        - train.normalize_returns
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
        - cpreplicate/cli.py
        - cpreplicate/config.py
        - cpreplicate/evaluate.py
        - cpreplicate/baseline.py
        - cpreplicate/stats.py
        - data/train/gamma-${item}
      params:
        - evaluate.trials
        - evaluate.mode
        - evaluate.seed
      metrics:
        - data/eval/gamma-${item}.json:
            cache: false

  figures:
    cmd: cpreplicate figures
    deps:
      - cpreplicate/cli.py
      - cpreplicate/figures.py
      - cpreplicate/report.py
      - data/train
      - data/baseline
    params:
      - train.gammas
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
      - cpreplicate/cli.py
      - cpreplicate/report.py
      - cpreplicate/verdicts.py
      - cpreplicate/stats.py
      - paper/published.yaml
      - paper/errata.yaml
      - paper/templates
      - paper/figures
      - data/train
      - data/eval
      - data/baseline
    params:
      - train
      - evaluate
      - report
    outs:
      - paper/report.md:
          cache: false
      - paper/report.tex:
          cache: false
