"""The task: CartPole-v0's constants and physics (the paper's Eqs. 21-22), the physics
controllers of the baseline, and gymnasium episodes. Imports only cpreplicate.errors and
cpreplicate.dataio (its params vocabulary)."""
