"""cpreplicate: a reproducible replication of "Using the REINFORCE Algorithm to Solve the
Cartpole Problem" (physics baseline, seeded REINFORCE, evaluation, figures, report)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cpreplicate")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
