# One block per pipeline stage (dvc.yaml lists which keys each stage reads).
# Every field is documented in cpreplicate/config.py; unknown keys are errors.
baseline:
  controllers: [paper, pole-and-cart, lqr]
  trials: 100
  seed: 0

train:
  gammas: [1.0, 0.99, 0.95, 0.9, 0.75, 0.5, 0.25, 0.1]
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
  gamma1_seeds: 40
  optimizer: adam
  lr: 0.01
  normalize_returns: true
  dropout: 0.0
  max_episodes: 10000
  stop: gym
  threads: 1
  checkpoint_every: 500
  backend: torch
  dtype: float32

evaluate:
  trials: 100
  mode: both
  seed: 0

figures:
  window: 10

report:
  confidence: 0.95
  reference_timing: paper/reference_timing.json
