"""Collects the throughput of every benchmark, prints the ratios to the reference loop and
writes them to benchmarks/results.md, the committed file the README's speed table quotes
(tests/test_readme.py checks the README against it)."""

from __future__ import annotations

import os
import platform
from importlib.metadata import version
from pathlib import Path

RESULTS: dict[str, float] = {}  # name -> learner-steps per second (mean over rounds)
RESULTS_FILE = Path(__file__).with_name("results.md")


def table() -> list[str]:
    ref = RESULTS["reference"]
    rows = ["| run | learner-steps/s | ratio to reference |", "| --- | ---: | ---: |"]
    rows += [f"| {name} | {rate:,.0f} | {rate / ref:.1f}x |" for name, rate in RESULTS.items()]
    return rows


def pytest_terminal_summary(terminalreporter, config):
    if "reference" not in RESULTS:
        return
    tr = terminalreporter
    tr.section("training throughput (learner-steps per second, ratio to the reference loop)")
    for line in table():
        tr.write_line(line)
    if config.getoption("keyword") or config.getoption("markexpr"):
        return  # a partial run does not replace the committed table
    machine = f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, torch {version('torch')}, numba {version('numba')}"
    RESULTS_FILE.write_text(
        "# Training throughput\n\n"
        "Written by `python3 tasks.py bench` (benchmarks/test_throughput.py), every row measured in\n"
        f"the same run, side by side. Machine: {machine}.\n\n" + "\n".join(table()) + "\n"
    )
    tr.write_line(f"wrote {RESULTS_FILE}")
