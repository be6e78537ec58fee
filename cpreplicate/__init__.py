"""cpreplicate: a reproducible replication of "Using the REINFORCE Algorithm to Solve the
Cartpole Problem" (physics baseline, seeded REINFORCE, evaluation, figures, report)."""


def __getattr__(name: str):
    # `__version__` on first use: importlib.metadata costs ~20 ms, and the console script
    # must reach its signal handlers (cpreplicate.__main__) as early as it can
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("cpreplicate")
        except PackageNotFoundError:  # running from a source tree that was never installed
            return "0.0.0+unknown"
    raise AttributeError(f"module 'cpreplicate' has no attribute {name!r}")
