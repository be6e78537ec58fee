# Every number and claim of Sections 4 and 5 (and the abstract's summary of them) of
# "Using the REINFORCE Algorithm to Solve the Cartpole Problem".
#
# This file is the only place these numbers are written down: cpreplicate/analysis/,
# cpreplicate/report.py and paper/templates/ read them from here (params report.published).
# Its schema is cpreplicate/analysis/claims.py (Published): an unknown key or value is an error.
#
# Per claim:
#   id        stable identifier (used by the report and the tests)
#   section   where the text comes from
#   quote     the paper's words (verbatim, LaTeX markup of the extracted text replaced by Unicode)
#   what      a short label for tables
#   plain     the claim in one plain sentence (the report's summary); default: what
#   figures   the figures (names in paper/figures/manifest.json) that show its data, best first;
#             the report draws each figure at the first claim naming it, a name not rendered is skipped
#   kind      what sort of statement it is (cpreplicate/analysis/verdict.py CLAIM_KINDS):
#               single-run   one published run (the paper ran one per gamma): judged by where it
#                            falls among our single runs
#               population   a statement about the method: judged across seeds, paired by seed
#               arithmetic   the paper's own numbers checked against each other
#               external     another algorithm's number, not re-run
#               hardware     a wall time, normalised by a straightforward loop timed on this machine
#             Every claim ends as confirmed, consistent, contradicted, undetermined or untestable as
#             stated (verdict.py says what each means); the tally counts each word.
#   check     the rule that decides it (cpreplicate/analysis/verdict.py CHECK_KINDS); RULES states each.
#             An external claim names none: it is untestable as stated
#   parents   the claims it is a function of (arithmetic on them, or a claim split into parts)
#   printed   the number as the paper prints it (shown in the headline table)
#   value     the published number (claims with a value get a row in the headline table)
#   subject   which reproduced data the check reads (see cpreplicate/analysis/gather.py); source leader
#             is the leader stage's data/leader/<config>/ (the Section 4.2 claims)
#   untestable  why the claim as stated cannot be tested here: its verdict is "untestable as stated",
#             and its check's comparison on this machine is reported as its parts
#   decided_by  (the population checks across training seeds: trend, fastest, low_fails,
#             perfect_share, beats_reference) how many seeds per gamma decide it (`seeds`, the first
#             set: train.seeds, train.gamma1_seeds) and how many fresh seeds (`fresh`:
#             report.fresh_seeds) must give the same word, with `why`; written down before the fresh
#             seeds were looked at. A verdict the fresh seeds do not repeat is undetermined
#             (cpreplicate/analysis/stability.py)
#   readings  (outperforms) other controllers that also do what the claim describes: each is judged
#             as `better` is and shown beside the verdict, which stays the literal reading's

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
    plain: "The physics baseline (minimise the pole's next angular velocity) averages 193.17 ± 12.90 steps over 100 trials."
    figures: [baseline-returns]
    quote: "The physical approach to the cartpole problem which minimized the angular velocity of the cartpole pendulum achieved an average reward of 193.17 ± 12.90."
    kind: single-run          # one published evaluation run of 100 trials
    check: trial_mean
    value: 193.17
    spread: 12.90
    trials: 100
    unit: steps
    subject: {source: baseline, controller: paper}

  - id: baseline-below-gym
    section: "4, 5"
    printed: "mean below 195.0"
    what: "Physics baseline does not meet Gym's solved threshold"
    plain: "The physics baseline does not meet Gym's solved threshold (a mean of 195 steps)."
    figures: [baseline-returns]
    quote: "A priori physical solutions do not appear to solve the cartpole problem to OpenAI Gym's standards."
    kind: population          # about the controller: its expected return is below the threshold
    check: below_threshold
    parents: [baseline-mean]
    value: 195.0
    threshold: 195.0
    unit: steps
    subject: {source: baseline, controller: paper}

  - id: reinforce-eval-gamma1
    section: "4"
    printed: "200.0 ± 0.0"
    what: "REINFORCE (gamma = 1), 100 evaluation trials all perfect after its 6,579 episodes"
    plain: "After 6,579 episodes REINFORCE with gamma = 1 scores 200.0 ± 0.0: all 100 evaluation trials are perfect."
    figures: [figure4]
    quote: "The REINFORCE algorithm achieved an average reward of 200.0 ± 0.0 after training for 6,579 episodes."
    kind: single-run
    check: outcome_share
    outcome: published_run    # one outcome per seed: it stops near the published episodes and every trial hits the cap
    parents: [reinforce-train-episodes]
    episodes_from: reinforce-train-episodes
    value: 200.0
    spread: 0.0
    unit: steps
    subject: {source: eval, gamma: 1.0, mode: sample}

  - id: reinforce-train-episodes
    section: "4"
    printed: "6,579 episodes"
    what: "Episodes REINFORCE (gamma = 1) trained for"
    plain: "REINFORCE with gamma = 1 trained for 6,579 episodes."
    figures: [episodes-to-solve, km-episodes]
    quote: "The REINFORCE algorithm achieved an average reward of 200.0 ± 0.0 after training for 6,579 episodes."
    kind: single-run
    check: single_run_time    # episodes until Gym's rule is met; unsolved runs censored at the budget
    value: 6579
    unit: episodes
    subject: {source: train, gamma: 1.0}

  - id: reinforce-train-minutes
    section: "4"
    printed: "8.86 minutes"
    what: "REINFORCE (gamma = 1) training wall time"
    plain: "That training took 8.86 minutes."
    quote: "It took the REINFORCE algorithm 8.86 minutes to train."
    kind: hardware
    check: hardware
    parents: [reinforce-train-episodes]
    episodes_from: reinforce-train-episodes
    value: 8.86
    unit: minutes
    subject: {source: train, gamma: 1.0}

  - id: leaderboard-episodes
    section: "4.2"
    printed: "306 episodes (200.00 ± 0.00)"
    what: "Leading Gym-leaderboard algorithm (DQN): episodes before solve"
    plain: "The Gym leaderboard's leading algorithm, a DQN, scores 200.00 ± 0.00 after 306 episodes."
    figures: [algorithms]
    quote: "The leading algorithm for the cartpole problem on OpenAI Gym achieved an average reward of 200.00 ± 0.00 after 306 episodes."
    kind: single-run          # one published run of the leaderboard's DQN, re-run by the leader stage
    check: single_run_time    # Gym's episodes before solve (the leaderboard's measure); unsolved runs censored
    value: 306
    reward: 200.0
    unit: episodes
    subject: {source: leader, config: leaderboard, sensitivity: [zoo]}

  - id: leaderboard-minutes
    section: "4.2"
    printed: "12 minutes"
    what: "Leading Gym-leaderboard algorithm (DQN): training time"
    plain: "The leading DQN took 12 minutes to train."
    figures: [algorithms]
    quote: "This algorithm took 12 minutes to train."
    kind: hardware            # normalised by stable-baselines3's DQN timed on this machine
    check: hardware
    parents: [leaderboard-episodes]
    episodes_from: leaderboard-episodes
    value: 12
    unit: minutes
    subject: {source: leader, config: leaderboard}

  - id: time-share-vs-leader
    section: "4.2"
    printed: "74%"
    what: "REINFORCE training time as a share of the leader's"
    plain: "REINFORCE trains in 74% of the leading DQN's time."
    figures: [algorithms]
    quote: "The REINFORCE algorithm competes well with the leading algorithm in terms of average reward, and takes only 74% of the time to train."
    kind: population          # the two methods on equal terms: both straightforward per-step loops, this machine
    check: ratio
    parents: [reinforce-train-minutes, leaderboard-minutes]
    ratio: "REINFORCE's wall time to Gym's rule / the leaderboard DQN's"
    numerator: {source: leader, config: reference, measure: seconds}
    denominator: {source: leader, config: leaderboard, measure: seconds}
    bound: 1.0                # the claim's direction: REINFORCE takes less time (the printed 74% is one run per side)
    untestable: "the 74% divides the paper's REINFORCE time, taken on its machine, by the leaderboard entry's 12 minutes, taken with another codebase on another machine, and neither can be re-run here"
    sensitivity:
      - {label: "zoo DQN as the leader", denominator: {config: zoo}}
    value: 0.74
    unit: share

  - id: episode-share-leader
    section: "4.2"
    printed: "less than 5%"
    what: "Leader's episodes as a share of REINFORCE's"
    plain: "The leading DQN needs less than 5% of REINFORCE's training episodes."
    figures: [algorithms]
    quote: "Still, the leading algorithm takes less than 5% of the training episodes of REINFORCE to achieve the perfect average reward."
    kind: population          # the two methods' episodes to Gym's rule, like with like
    check: ratio
    parents: [leaderboard-episodes, reinforce-train-episodes]
    ratio: "the leaderboard DQN's episodes before solve / REINFORCE's (gamma = 1)"
    numerator: {source: leader, config: leaderboard, measure: episodes}
    denominator: {source: train, gamma: 1.0, measure: episodes}
    bound: 0.05
    sensitivity:
      - {label: "zoo DQN as the leader", numerator: {config: zoo}}
      - {label: "episodes trained (before solve + the 100 of the window)", numerator: {measure: trained_episodes}, denominator: {measure: trained_episodes}}
    value: 0.05
    unit: share

  - id: gamma025-never-perfect
    section: "Figure 5 caption"
    printed: "no perfect score after 10,000 episodes"
    what: "gamma = 0.25: no perfect (200-step) episode within 10,000 episodes"
    plain: "With gamma = 0.25, no episode reaches 200 steps within 10,000 episodes."
    figures: [figure5, figure5-all-seeds]
    quote: "For γ = .25, the REINFORCE algorithm does not achieve a perfect score even after 10,000 training episodes."
    kind: single-run
    check: outcome_share
    outcome: never_perfect
    value: 10000
    unit: episodes
    subject: {source: curves, gamma: 0.25}

  - id: gamma01-never-balances
    section: "4.1, Figure 5 caption"
    what: "gamma = 0.1 never balances the pole for more than a few steps"
    plain: "With gamma = 0.1, the pole is never balanced for more than a few steps."
    figures: [figure5, figure5-all-seeds]
    quote: "When γ = 0.1, the REINFORCE algorithm fails to stabilize the pendulum even for a few time steps."
    kind: single-run
    check: outcome_share
    outcome: never_balances
    subject: {source: curves, gamma: 0.1}

  - id: gamma-ordering-episodes
    section: "4.1, Figure 4 caption, abstract"
    what: "Higher gamma learns in fewer episodes (monotone form)"
    plain: "The higher the discount factor, the fewer the episodes REINFORCE needs to learn."
    figures: [figure4, figure4-all-seeds, episodes-to-solve]
    quote: "The higher discount factors achieve a higher number of steps over fewer episodes of training. [...] Lower discount factors result in the REINFORCE algorithm taking more training episodes to achieve near perfect rewards (200 steps). [...] Performance was best when using a discount factor of one, and worse with lower discount factors."
    kind: population
    check: trend
    metric: episodes_to_solve   # Gym's episodes before solve per seed; unsolved: ranked last, no value
    direction: decreasing
    among_from: 0.5             # tested among gamma >= 0.5: below it the failure is low-gamma-fails' claim
    subject: {source: train}
    decided_by:               # written before the fresh seeds were trained or looked at
      seeds: 20
      fresh: 20
      why: "The 20 seeds every gamma trains, paired across the gammas it ranks; 20 fresh seeds paired the same way repeat the test at the same power, so a word they do not repeat hangs on the draw."

  - id: gamma1-fastest
    section: "4.1, Figure 4 caption, abstract"
    what: "gamma = 1 learns fastest among gamma >= 0.5"
    plain: "Among gamma >= 0.5, gamma = 1 learns fastest."
    figures: [episodes-to-solve]
    quote: "Performance was best when using a discount factor of one, and worse with lower discount factors."
    kind: population
    check: fastest
    parents: [gamma-ordering-episodes]
    best_gamma: 1.0
    among_from: 0.5
    subject: {source: train}
    decided_by:               # written before the fresh seeds were trained or looked at
      seeds: 20
      fresh: 20
      why: "Its sign tests pair the 20 seeds every gamma trains; 20 fresh seeds, paired alike, repeat them at the same power."

  - id: low-gamma-fails
    section: "4.1, Figure 5 caption"
    what: "Low gamma (<= 0.25) fails where moderate gamma (0.5) learns"
    plain: "Low discount factors (gamma = 0.25 and 0.1) fail where gamma = 0.5 learns."
    figures: [figure5-all-seeds, episodes-to-solve]
    quote: "Lower discount factors result in the REINFORCE algorithm taking more training episodes to achieve near perfect rewards (200 steps)."
    kind: population
    check: low_fails
    parents: [gamma-ordering-episodes]
    low: [0.25, 0.1]
    moderate: 0.5
    subject: {source: train}
    decided_by:               # written before the fresh seeds were trained or looked at
      seeds: 20
      fresh: 20
      why: "Fisher's test compares 20 seeds per gamma, enough to tell 0 to 2 solved from gamma = 0.5's share; 20 fresh seeds per gamma repeat it at the same power."

  - id: gamma-ordering-reward
    section: "5"
    what: "Higher gamma gives higher average reward"
    plain: "The higher the discount factor, the higher the average reward."
    figures: [performance-profile]
    quote: "It was found that higher discount factors lead to higher average rewards, with a discount factor of one yielding the perfect average reward."
    kind: population
    check: trend
    metric: eval_mean           # mean evaluation return per seed (sample mode)
    direction: increasing
    among_from: 0.5             # tested among gamma >= 0.5: below it the failure is low-gamma-fails' claim
    subject: {source: eval, mode: sample}
    decided_by:               # written before the fresh seeds were trained or looked at
      seeds: 20
      fresh: 20
      why: "The 20 seeds every gamma trains and evaluates, paired across the gammas it ranks; 20 fresh seeds paired the same way repeat the test at the same power."

  - id: gamma1-perfect-reward   # the second half of gamma-ordering-reward's sentence, judged on its own
    section: "5"
    what: "gamma = 1 yields the perfect average reward"
    plain: "Gamma = 1 yields the perfect average reward."
    quote: "It was found that higher discount factors lead to higher average rewards, with a discount factor of one yielding the perfect average reward."
    kind: population          # about the method: a typical gamma = 1 run evaluates perfectly
    check: perfect_share
    parents: [gamma-ordering-reward]
    subject: {source: eval, gamma: 1.0, mode: sample}
    decided_by:               # written before the fresh seeds were trained or looked at
      seeds: 40
      fresh: 40
      why: "Gamma = 1 trains 40 seeds (train.gamma1_seeds, chosen for its single-run claims), which narrows the share's interval to about 0.3; 40 fresh seeds repeat it at the same power."

  - id: reinforce-beats-physics
    section: "abstract, 5"
    what: "REINFORCE greatly outperforms the physics solution"
    plain: "REINFORCE greatly outperforms the physics baseline."
    figures: [baseline-returns]
    quote: "The REINFORCE algorithm greatly outperformed the physical solution and was competitive with other reinforcement learning algorithms. [...] Solutions found through reinforcement learning can achieve better average rewards than an algorithm which solely aims to minimize the angular velocity of the cartpole pendulum."
    kind: population
    check: beats_reference
    better: {source: eval, gamma: 1.0, mode: sample, label: "REINFORCE (gamma = 1)"}
    worse: {source: baseline, controller: paper, label: "physics baseline"}
    decided_by:               # written before the fresh seeds were trained or looked at
      seeds: 40
      fresh: 40
      why: "The 40 seeds gamma = 1 trains and evaluates against the baseline's 1,000 trials; 40 fresh seeds repeat the interval at the same width."

  - id: cart-velocity-benchmark
    section: "5"
    what: "A rule that also damps cart velocity is a more competitive benchmark"
    plain: "A rule that also damps the cart's velocity would be a more competitive benchmark."
    figures: [baseline-returns]
    quote: "A physical solution which aims to minimize both the angular velocity of the pole and the velocity of the cart should be used as a more competitive benchmark in future research."
    kind: population
    check: outperforms
    better: {source: baseline, controller: pole-and-cart, label: "pole-and-cart rule"}
    worse: {source: baseline, controller: paper, label: "physics baseline"}
    # the verdict is the literal reading (a one-step rule scoring both velocities); LQR, which
    # regulates the pole's and the cart's velocity among the whole state, is the reading that does what it recommends
    readings:
      - {source: baseline, controller: lqr, label: "LQR (damps both velocities)"}
    references:
      - {source: eval, gamma: 1.0, mode: sample, label: "REINFORCE (gamma = 1)"}
