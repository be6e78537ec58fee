"""Collects the throughput of every benchmark and prints the ratios to the reference."""

from __future__ import annotations

RESULTS: dict[str, float] = {}  # name -> learner-steps per second (mean over rounds)


def pytest_terminal_summary(terminalreporter):
    if "reference" not in RESULTS:
        return
    ref = RESULTS["reference"]
    tr = terminalreporter
    tr.section("training throughput (learner-steps per second, ratio to the reference loop)")
    tr.write_line(f"| {'run':<22} | {'learner-steps/s':>15} | {'ratio':>7} |")
    tr.write_line(f"| {'-' * 22} | {'-' * 15}:| {'-' * 6}:|")
    for name, rate in RESULTS.items():
        tr.write_line(f"| {name:<22} | {rate:>15,.0f} | {rate / ref:>6.1f}x |")
