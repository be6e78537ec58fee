# Every number and claim of Sections 4 and 5 (and the abstract's summary of them) of
# "Using the REINFORCE Algorithm to Solve the Cartpole Problem".
#
# This file is the only place these numbers are written down: cpreplicate/verdicts.py,
# cpreplicate/report.py and paper/templates/ read them from here.
#
# Per claim:
#   id        stable identifier (used by the report and the tests)
#   section   where the text comes from
#   quote     the paper's words (verbatim, LaTeX markup of the extracted text replaced by Unicode)
#   what      a short label for tables
#   kind      which check in cpreplicate/verdicts.py decides the verdict:
#               mean_in_ci       published mean inside the bootstrap CI of the reproduced mean
#               below_threshold  reproduced mean (with its CI) lies below `threshold`
#               wall_time        training wall time; hardware differs, so a tolerance applies
#               external         a number about another algorithm; not re-run here
#               ratio            a ratio between a reproduced quantity and an external reference
#               never_perfect    no seed plays a `cap`-step episode within `value` episodes
#               never_balances   no seed's trailing mean rises above a "few steps" level
#               monotone         a per-gamma statistic is monotone in gamma, `best_gamma` best
#               outperforms      one reproduced population is better than another
#   printed   the number as the paper prints it (shown in the headline table)
#   value     the published number (claims with a value get a row in the headline table)
#   subject   which reproduced data the check reads (see cpreplicate/report.py)

paper: "Using the REINFORCE Algorithm to Solve the Cartpole Problem"

# Facts about the environment that the paper states and the checks need.
constants:
  gym_threshold:
    value: 195.0
    section: "4"
    quote: "OpenAI Gym considers their cartpole problem environment to be solved when an algorithm can achieve an average reward of 195.0 over 100 trials."
  gym_trials:
    value: 100
    section: "4"
    quote: "an average reward of 195.0 over 100 trials"
  episode_cap:
    value: 200
    section: "4.1"
    quote: "Training episodes never last longer than 200 steps by design. Therefore, 200 is the maximum reward that can be achieved during a single training episode."
  sma_window:
    value: 10
    section: "Figure 4 caption"
    quote: "The orange curve is a 10 episode long simple moving average of the number of steps achieved."

claims:
  - id: baseline-mean
    section: "4"
    printed: "193.17 ± 12.90"
    what: "Physics baseline (minimise next angular velocity), mean return over 100 trials"
    quote: "The physical approach to the cartpole problem which minimized the angular velocity of the cartpole pendulum achieved an average reward of 193.17 ± 12.90."
    kind: mean_in_ci
    value: 193.17
    spread: 12.90
    unit: steps
    subject: {source: baseline, controller: paper}

  - id: baseline-below-gym
    section: "4, 5"
    printed: "mean below 195.0"
    what: "Physics baseline does not meet Gym's solved threshold"
    quote: "A priori physical solutions do not appear to solve the cartpole problem to OpenAI Gym's standards."
    kind: below_threshold
    value: 195.0
    threshold: 195.0
    unit: steps
    subject: {source: baseline, controller: paper}

  - id: reinforce-eval-gamma1
    section: "4"
    printed: "200.0 ± 0.0"
    what: "REINFORCE (gamma = 1), mean return over 100 evaluation trials"
    quote: "The REINFORCE algorithm achieved an average reward of 200.0 ± 0.0 after training for 6,579 episodes."
    kind: mean_in_ci
    value: 200.0
    spread: 0.0
    unit: steps
    subject: {source: eval, gamma: 1.0, mode: sample}

  - id: reinforce-train-episodes
    section: "4"
    printed: "6,579 episodes"
    what: "Episodes REINFORCE (gamma = 1) trained for"
    quote: "The REINFORCE algorithm achieved an average reward of 200.0 ± 0.0 after training for 6,579 episodes."
    kind: mean_in_ci
    value: 6579
    unit: episodes
    subject: {source: train_episodes, gamma: 1.0}

  - id: reinforce-train-minutes
    section: "4"
    printed: "8.86 minutes"
    what: "REINFORCE (gamma = 1) training wall time"
    quote: "It took the REINFORCE algorithm 8.86 minutes to train."
    kind: wall_time
    value: 8.86
    unit: minutes
    subject: {source: train_minutes, gamma: 1.0}

  - id: leaderboard-episodes
    section: "4.2"
    printed: "306 episodes (200.00 ± 0.00)"
    what: "Leading Gym-leaderboard algorithm: episodes before solve"
    quote: "The leading algorithm for the cartpole problem on OpenAI Gym achieved an average reward of 200.00 ± 0.00 after 306 episodes."
    kind: external
    value: 306
    reward: 200.0
    unit: episodes

  - id: leaderboard-minutes
    section: "4.2"
    printed: "12 minutes"
    what: "Leading Gym-leaderboard algorithm: training time"
    quote: "This algorithm took 12 minutes to train."
    kind: external
    value: 12
    unit: minutes

  - id: time-share-vs-leader
    section: "4.2"
    printed: "74%"
    what: "REINFORCE training time as a share of the leader's"
    quote: "The REINFORCE algorithm competes well with the leading algorithm in terms of average reward, and takes only 74% of the time to train."
    kind: ratio
    value: 0.74
    unit: share
    relation: approx          # the share itself, within the wall-time tolerance
    form: reproduced/reference
    reference: leaderboard-minutes
    paper_reproduced: reinforce-train-minutes   # the paper's own numerator, for an arithmetic check
    subject: {source: train_minutes, gamma: 1.0}

  - id: episode-share-leader
    section: "4.2"
    printed: "less than 5%"
    what: "Leader's episodes as a share of REINFORCE's"
    quote: "Still, the leading algorithm takes less than 5% of the training episodes of REINFORCE to achieve the perfect average reward."
    kind: ratio
    value: 0.05
    unit: share
    relation: lt              # the share is below `value`
    form: reference/reproduced
    reference: leaderboard-episodes
    paper_reproduced: reinforce-train-episodes
    subject: {source: train_episodes, gamma: 1.0}

  - id: gamma025-never-perfect
    section: "Figure 5 caption"
    printed: "no perfect score after 10,000 episodes"
    what: "gamma = 0.25: no perfect (200-step) episode within 10,000 episodes"
    quote: "For γ = .25, the REINFORCE algorithm does not achieve a perfect score even after 10,000 training episodes."
    kind: never_perfect
    value: 10000
    unit: episodes
    subject: {source: curves, gamma: 0.25}

  - id: gamma01-never-balances
    section: "4.1, Figure 5 caption"
    what: "gamma = 0.1 never balances the pole for more than a few steps"
    quote: "When γ = 0.1, the REINFORCE algorithm fails to stabilize the pendulum even for a few time steps."
    kind: never_balances
    subject: {source: curves, gamma: 0.1}

  - id: gamma-ordering-episodes
    section: "4.1, Figure 4 caption, abstract"
    what: "Higher gamma learns in fewer episodes; gamma = 1 best"
    quote: "The higher discount factors achieve a higher number of steps over fewer episodes of training. [...] Lower discount factors result in the REINFORCE algorithm taking more training episodes to achieve near perfect rewards (200 steps). [...] Performance was best when using a discount factor of one, and worse with lower discount factors."
    kind: monotone
    metric: episodes_to_solve   # Gym's episodes before solve per seed; unsolved = the budget
    direction: decreasing
    best_gamma: 1.0
    subject: {source: train_summary}

  - id: gamma-ordering-reward
    section: "5"
    what: "Higher gamma gives higher average reward; gamma = 1 perfect"
    quote: "It was found that higher discount factors lead to higher average rewards, with a discount factor of one yielding the perfect average reward."
    kind: monotone
    metric: eval_mean           # mean evaluation return per seed (sample mode)
    direction: increasing
    best_gamma: 1.0
    subject: {source: eval, mode: sample}

  - id: reinforce-beats-physics
    section: "abstract, 5"
    what: "REINFORCE greatly outperforms the physics solution"
    quote: "The REINFORCE algorithm greatly outperformed the physical solution and was competitive with other reinforcement learning algorithms. [...] Solutions found through reinforcement learning can achieve better average rewards than an algorithm which solely aims to minimize the angular velocity of the cartpole pendulum."
    kind: outperforms
    better: {source: eval, gamma: 1.0, mode: sample, label: "REINFORCE (gamma = 1)"}
    worse: {source: baseline, controller: paper, label: "physics baseline"}

  - id: cart-velocity-benchmark
    section: "5"
    what: "A rule that also damps cart velocity is a more competitive benchmark"
    quote: "A physical solution which aims to minimize both the angular velocity of the pole and the velocity of the cart should be used as a more competitive benchmark in future research."
    kind: outperforms
    better: {source: baseline, controller: pole-and-cart, label: "pole-and-cart rule"}
    worse: {source: baseline, controller: paper, label: "physics baseline"}
    references:
      - {source: baseline, controller: lqr, label: "LQR (strong physics reference)"}
      - {source: eval, gamma: 1.0, mode: sample, label: "REINFORCE (gamma = 1)"}
