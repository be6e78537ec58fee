"""Bit for bit on every CPU: training and evaluation under every math-kernel dispatch this
machine can be forced into give the same files.

Each variant runs tests/dispatch_workload.py (gamma 1.0 and 0.9 in float32 and float64, a
`stop: all` run, a dropout run, two sensitivity cells trained together, each evaluated) in a fresh
process, with the variable set before anything is imported:

* ATEN_CPU_CAPABILITY=default / avx2: torch's element-wise kernels compiled without and
  with AVX2 and FMA (torch's init and optimizers take other bits under each);
* MKL_CBWR=COMPATIBLE: MKL's conditional numerical reproducibility, its SSE2 code path;
* NUMBA_CPU_NAME=generic: numba compiling for a baseline x86-64, without AVX or FMA;
* GLIBC_TUNABLES masking AVX, AVX2 and FMA: libm's other code paths (cos, sin).

OPENBLAS_CORETYPE is never set: some machines set it on purpose, and the compiled backend
calls no BLAS. The torch backend fails this test (its curves differ under
ATEN_CPU_CAPABILITY=default and MKL_CBWR=COMPATIBLE): `python tests/dispatch_workload.py
OUT torch` under each variant shows it.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

WORKLOAD = Path(__file__).parents[1] / "dispatch_workload.py"
VARIANTS = {
    "as is": {},
    "aten default": {"ATEN_CPU_CAPABILITY": "default"},
    "aten avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
    "mkl compatible": {"MKL_CBWR": "COMPATIBLE"},
    "numba generic": {"NUMBA_CPU_NAME": "generic"},
    "libm without fma/avx2": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"},
}


def _run(out: Path, extra: dict[str, str]) -> dict:
    env = {**os.environ, **extra}
    if "NUMBA_CPU_NAME" in extra:  # generic code is compiled anew, into its own cache
        env["NUMBA_CACHE_DIR"] = str(out.parent / "numba-generic")
    done = subprocess.run([sys.executable, str(WORKLOAD), str(out)], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.splitlines()[-1])


@pytest.mark.slow
@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="the variants are x86-64's")
def test_every_forced_dispatch_gives_the_same_files(tmp_path):
    with cf.ThreadPoolExecutor(2) as pool:  # two cores: two variants at a time
        futures = {name: pool.submit(_run, tmp_path / f"run-{i}", extra) for i, (name, extra) in enumerate(VARIANTS.items())}
        got = {name: f.result() for name, f in futures.items()}
    reference = got["as is"]
    assert len(reference) == 8 and all(len(v) == 4 for v in reference.values())  # 8 runs x 4 outputs
    for name, result in got.items():
        differ = [f"{run}/{k}" for run in reference for k in reference[run] if result[run][k] != reference[run][k]]
        assert not differ, f"{name}: {differ}"
