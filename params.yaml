# One block per pipeline stage (dvc.yaml lists which keys each stage reads).
# Every field is documented in cpreplicate/dataio/config.py; unknown keys are errors.
baseline:
  controllers: [paper, pole-and-cart, lqr]
  trials: 1000
  seed: 0

train:
  gammas: [1.0, 0.99, 0.95, 0.9, 0.75, 0.5, 0.25, 0.1]
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
  gamma1_seeds: 40
  optimizer: adam
  lr: 0.01
  normalize_returns: true
  discount_weights: false
  dropout: 0.0
  max_episodes: 10000
  stop: gym
  threads: 1
  checkpoint_every: 500
  backend: compiled
  dtype: float32
  executor: local
  workers: null  # every available core; never changes a result

# Why the paper differs (issue 11; docs in cpreplicate/dataio/config.py: SensitivityParams, CellParams).
# Each cell changes the train block's choices named in it; every learner records every stop
# rule (gym, ema, ema-2017, perfect-100) and its policy then, and stops once all have fired.
sensitivity:
  seeds: 20          # seeds 0..19 per cell at gamma = 1
  sweep_seeds: 10    # seeds 0..9 per swept cell at every train.gamma
  # at gamma = 1, sgd-scaled is sgd and discount-weights is default (200 / G_max = gamma^t = 1):
  # they differ only at the other gammas, so they are swept
  sweep: [default, sgd, sgd-scaled, discount-weights]  # and the best cell at gamma = 1
  max_episodes: 10000
  default: default
  control: float64   # the negative control: its difference from default is the noise floor
  fresh_seeds: 20    # the winning (cell, rule) and default retrain seeds 20..39 at gamma = 1
  resamples: 1000    # paired bootstrap (one draw of seed numbers for every cell)
  bootstrap_seed: 20190501
  min_effect: 0.25   # a claim hinges on a choice moving its outcome share by >= this
  executor: local    # or ray (RAY_ADDRESS's cluster); never changes a result
  workers: null      # every available core (or cluster CPU)
  pilot:
    lrs: [0.1, 0.03, 0.01, 0.003, 0.001, 0.0003, 0.0001, 0.00003, 0.00001]
    seeds: [100, 101, 102, 103, 104]
    episodes: 300
  cells:
    default:
      describe: "the train block's choices (Adam 1e-2, standardised returns)"
    raw:
      describe: "raw returns G_t, as Algorithm 2 writes them"
      normalize_returns: false
    adam-1e-3:
      describe: "Adam with a ten times smaller step"
      lr: 0.001
    sgd:
      describe: "plain gradient ascent (Eq. 7) on raw returns, the pilot's step"
      optimizer: sgd
      lr: pilot
      normalize_returns: false
    sgd-scaled:
      describe: "sgd with the step scaled by 200 / G_max(gamma)"
      optimizer: sgd
      lr: pilot
      normalize_returns: false
      scale_lr: true
    discount-weights:
      describe: "the gamma^t factor of Eq. 23"
      discount_weights: true
    float64:
      describe: "negative control: float64 arithmetic"
      dtype: float64

evaluate:
  trials: 100
  mode: both
  seed: 0

figures:
  window: 10

report:
  confidence: 0.95
  reference_timing: paper/reference_timing.json
  published: paper/published.yaml
  # Verdict stability (issue 21, item 7): the fresh seed set, trained and evaluated by the
  # train-fresh and evaluate-fresh stages into data/fresh/ with the train block's settings;
  # disjoint from train.seeds at every gamma (0-19, and 0-39 at gamma = 1), the same seeds at
  # every gamma so the paired tests pair them
  fresh_seeds: [40, 41, 42, 43, 44, 45, 46, 47, 48, 49, 50, 51, 52, 53, 54, 55, 56, 57, 58, 59]
  fresh_gamma1_seeds: 40  # 40-79 at gamma = 1, as many as the first set has there
  stability_resamples: 200  # seed-bootstrap resamples of each population verdict
  stability_seed: 0

# The Gym leaderboard's DQN, zoo's DQN and PPO beside REINFORCE (issue 13; docs in
# cpreplicate/dataio/config.py: LeaderParams, DQNConfig, PPOConfig). Budgets: zoo's n_timesteps
# (DQN 5e4, PPO 1e5; DLR-RM/rl-baselines3-zoo hyperparams/{dqn,ppo}.yml, CartPole-v1, commit 22e3ff2).
leader:
  configs: [leaderboard, ppo]  # zoo met Gym's rule in no pilot run within 200,000 steps (benchmarks/leader_pilot.json)
  n_seeds: 10
  executor: local  # or ray (RAY_ADDRESS's cluster); never changes a result, wall times aside
  workers: 2
  reference_seeds: 10
  reference_max_episodes: 10000  # train.max_episodes: censors as REINFORCE's own runs do
  arithmetic: native  # pinned: the same bytes on every CPU, about 2x the stage's time
  leaderboard:  # published: 16-16 ReLU, Adam 1e-3, gamma 0.99, replay 1000; the rest chosen
    total_timesteps: 200000  # the pilot's runs met Gym's rule at 145,871 and 146,134 steps (benchmarks/leader_pilot.json)
    net_arch: [16, 16]
    learning_rate: 0.001
    buffer_size: 1000
    learning_starts: 100
    batch_size: 32
    tau: 1.0
    gamma: 0.99
    train_freq: 4
    gradient_steps: 1
    target_update_interval: 500  # OpenAI baselines' 2017 deepq default (100 made Q diverge)
    exploration_fraction: 0.1
    exploration_initial_eps: 1.0
    exploration_final_eps: 0.05
    max_grad_norm: 10.0
  zoo:  # rl-baselines3-zoo hyperparams/dqn.yml CartPole-v1 at commit 22e3ff2450fd92033f7f032915e1f64894a09584
    total_timesteps: 50000
    net_arch: [256, 256]
    learning_rate: 0.0023
    buffer_size: 100000
    learning_starts: 1000
    batch_size: 64
    tau: 1.0
    gamma: 0.99
    train_freq: 256
    gradient_steps: 128
    target_update_interval: 10
    exploration_fraction: 0.16
    exploration_initial_eps: 1.0
    exploration_final_eps: 0.04
    max_grad_norm: 10.0
  ppo:  # stable-baselines3 2.x PPO defaults
    total_timesteps: 100000
    learning_rate: 0.0003
    n_steps: 2048
    batch_size: 64
    n_epochs: 10
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
