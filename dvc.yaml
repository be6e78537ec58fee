# `dvc repro` regenerates every result from params.yaml and the code.
stages:
  baseline:
    cmd:
      - cpreplicate baseline --controller paper
      - cpreplicate baseline --controller pole-and-cart
      - cpreplicate baseline --controller lqr
    deps:
      - cpreplicate/baseline.py
      - cpreplicate/controllers.py
      - cpreplicate/physics.py
    params:
      - baseline.trials
      - baseline.seed
    metrics:
      - data/baseline/paper/metrics.json:
          cache: false
      - data/baseline/pole-and-cart/metrics.json:
          cache: false
      - data/baseline/lqr/metrics.json:
          cache: false
    outs:
      - data/baseline/paper/returns.csv
      - data/baseline/pole-and-cart/returns.csv
      - data/baseline/lqr/returns.csv

  train:
    foreach: ${train.gammas}
    do:
      cmd: cpreplicate train --gamma ${item}
      deps:
        - cpreplicate/reinforce.py
        - cpreplicate/backprop.py
        - cpreplicate/physics.py
        - cpreplicate/config.py
      params:
        - train.seeds
        - train.optimizer
        - train.lr
        - train.normalize_returns
        - train.dropout
        - train.max_episodes
        - train.stop
        - train.backend
        - train.dtype
      outs:
        - data/train/gamma-${item}

  evaluate:
    foreach: ${train.gammas}
    do:
      cmd: cpreplicate evaluate --gamma ${item}
      deps:
        - cpreplicate/evaluate.py
        - cpreplicate/baseline.py
        - data/train/gamma-${item}
      params:
        - evaluate.trials
        - evaluate.mode
        - evaluate.seed
      metrics:
        - data/eval/gamma-${item}.json:
            cache: false
