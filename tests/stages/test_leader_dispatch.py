"""With `leader.arithmetic: pinned` the leader stage's outputs do not depend on the CPU's kernels.

torch picks its arithmetic by CPU: ATen's vectorised kernels (ATEN_CPU_CAPABILITY default,
avx2, avx512) and MKL's code path (MKL_CBWR). Two variants a machine can force from the
environment stand in for two CPUs here; the stage must write the same bytes under both,
also when the process that drives it loaded torch with the machine's own kernels first
(benchmarks/leader_dispatch.py has the whole matrix of variants and configurations)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from conftest import REPO
from cpreplicate.dataio import formats as F
from cpreplicate.dataio.config import Params

# glibc >= 2.33 spells the hardware capabilities without the old "_Usable" suffix
GLIBC_MASK = "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"
VARIANTS = {
    # the machine's own kernels in the driver (AVX2 here), torch loaded before the stage runs
    "machine": {},
    # ATen's scalar kernels and libm's paths without FMA/AVX2 in the driver
    "scalar-no-fma": {"ATEN_CPU_CAPABILITY": "default", "GLIBC_TUNABLES": GLIBC_MASK},
}
DRIVER = textwrap.dedent("""
    import json, sys
    import torch  # loaded first, with whatever kernels this environment gives
    from cpreplicate.dataio.config import Params
    from cpreplicate.stages.leader import run_leader
    p = Params.model_validate(json.load(open(sys.argv[1])))
    run_leader(p, sys.argv[2], configs=["leaderboard"], workers=1)
    print(torch.backends.cpu.get_cpu_capability())
""")


def _params() -> Params:
    """One leaderboard DQN run of 400 steps and the reference loop on seed 0 for 100
    episodes: without the pinned arithmetic the reference curve of seed 0 parts between
    the two variants after about 70 episodes on this machine."""
    p = Params()
    lp = p.leader
    lp = lp.model_copy(update={"n_seeds": 1, "reference_seeds": 1, "reference_max_episodes": 100, "workers": 1,
                               "arithmetic": "pinned",
                               "leaderboard": lp.leaderboard.model_copy(update={"total_timesteps": 400})})
    return p.model_copy(update={"leader": lp, "evaluate": p.evaluate.model_copy(update={"trials": 5})})


@pytest.mark.slow
def test_stage_writes_the_same_bytes_under_forced_dispatch_variants(tmp_path):
    params = tmp_path / "params.json"
    params.write_text(json.dumps(_params().model_dump(mode="json")))
    procs = {}
    for name, extra in VARIANTS.items():
        env = {k: v for k, v in os.environ.items() if k not in ("ATEN_CPU_CAPABILITY", "MKL_CBWR", "GLIBC_TUNABLES")}
        env.update(extra, PYTHONPATH=str(REPO))
        procs[name] = subprocess.Popen([sys.executable, "-c", DRIVER, str(params), str(tmp_path / name)], env=env,
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    capability = {}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        capability[name] = out.split()[-1]
    assert capability["scalar-no-fma"] == "DEFAULT"
    a, b = (tmp_path / name for name in VARIANTS)
    for config, files in (("reference", (F.CURVES_NAME, F.SUMMARY_NAME)),
                          ("leaderboard", (F.CURVES_NAME, F.EVAL_NAME, F.SUMMARY_NAME))):
        for f in files:
            assert (a / config / f).read_bytes() == (b / config / f).read_bytes(), (config, f, capability)
    from cpreplicate.stages.leader import ARITHMETIC

    for config in ("reference", "leaderboard"):
        assert json.loads((a / config / F.SUMMARY_NAME).read_text())["arithmetic"] == ARITHMETIC
