"""CartPole-v0's task, defined once: the environment id, its episode cap and Gym's rule of
"solved" (a mean of at least 195 steps over 100 consecutive episodes). gymnasium's
registry holds the same numbers (tests/task/test_physics.py checks they agree)."""

ENV_ID = "CartPole-v0"
MAX_STEPS = 200  # the TimeLimit of CartPole-v0: a perfect episode lasts 200 steps
SOLVE_THRESHOLD = 195.0  # CartPole-v0's reward_threshold
GYM_WINDOW = 100  # consecutive episodes (or trials) Gym's rule averages over
PERFECT_RUN = GYM_WINDOW  # the perfect-100 stop rule: this many 200-step episodes in a row
