"""Which leader outputs depend on the CPU's kernels, and what pinning them costs (issue 18, item 6).

Runs one short job of every leader configuration (leaderboard DQN, zoo DQN, PPO, each
through `leader.run_job` with the stage's own configuration, and the paper-style reference
loop) in a fresh subprocess per environment variant, and prints, per variant and job, the
SHA-256 of what the stage would write from it (the curve and the evaluation returns) and of
the trained parameters, with the time per environment step:

    PYTHONPATH=. .venv/bin/python benchmarks/leader_dispatch.py             # the hash matrix
    PYTHONPATH=. .venv/bin/python benchmarks/leader_dispatch.py --timing    # time per step, pinned vs not

`--raw` runs the jobs without the leader's pinned arithmetic (`leader.ARITHMETIC`), to show
what the variants change by themselves.

Measured 2026-12-17 (AMD EPYC, AVX2 without AVX-512, 2 cores, glibc 2.36, torch 2.13.0,
MKL 2024.2, numpy 2.4.6), steps 5,000 (leaderboard, zoo), 4,096 (ppo), reference 150-300
episodes, seed 0, 20 evaluation trials:
- raw: ATEN_CPU_CAPABILITY=default and MKL_CBWR=COMPATIBLE (each alone and together)
  change the trained parameters of all four jobs and the curves of zoo's DQN and of the
  reference loop; ATEN_CPU_CAPABILITY=avx2 and NUMBA_CPU_NAME=generic change nothing
  (this CPU takes the AVX2 kernels anyway; nothing here is compiled by numba);
- pinned: every variant (the nine below) gives the same curves, evaluations and parameters.
  MKL_VERBOSE shows every MKL call (SGEMM; SGEQRF/SORGQR of PPO's orthogonal init) in
  CNR:COMPATIBLE mode, and ONEDNN_VERBOSE shows no oneDNN call at all;
- --timing (2 rounds, load average about 2.5; CPU time per step, best round): reference
  1.0138 / 0.8433 ms = 1.20x, leaderboard 1.18x, zoo 1.70x (1.32x and 1.99x by round),
  ppo 1.17x; wall-time ratios agree (1.22x, 1.19x, 1.82x, 1.18x). An earlier run at a load
  average of 7-9 gave wall ratios from 0.19x to 3.1x: on a busy machine use CPU time.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time

# the dispatch variants this machine can force from the environment
GLIBC_MASK = "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"  # glibc >= 2.33 names (the *_Usable spelling is ignored)
VARIANTS: dict[str, dict[str, str]] = {
    "none": {},
    "aten-default": {"ATEN_CPU_CAPABILITY": "default"},
    "aten-avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
    "mkl-compatible": {"MKL_CBWR": "COMPATIBLE"},
    "aten-default+mkl-compatible": {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE"},
    "numba-generic": {"NUMBA_CPU_NAME": "generic"},
    "glibc-no-avx2-fma": {"GLIBC_TUNABLES": GLIBC_MASK},
    # numpy >= 2.4 dispatches by groups: X86_V3 is its AVX2+FMA3 target (AVX2 alone is not a name)
    "numpy-no-avx2-fma": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"},
    "mkl-sse42": {"MKL_ENABLE_INSTRUCTIONS": "SSE4_2"},
}
JOB_STEPS = {"leaderboard": 5000, "zoo": 5000, "ppo": 4096}
REFERENCE_EPISODES = 150
TRIALS = 20


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()[:12]


def child(raw: bool, steps_scale: float) -> None:
    """One variant: every job in this process; one JSON line on stdout."""
    import cpreplicate.stages.leader as L
    from cpreplicate.dataio.config import Params
    from cpreplicate.dataio.rundata import REFERENCE

    if not raw:
        L.pin_arithmetic()  # what a leader worker does before torch loads
    import torch

    params = {}
    real_eval = L.evaluate_model

    def evaluate(model, *a):
        params["p"] = _sha(b"".join(v.detach().numpy().tobytes() for v in model.policy.state_dict().values()))
        return real_eval(model, *a)

    L.evaluate_model = evaluate
    p = Params()
    lp = p.leader.model_copy(update={"n_seeds": 1, "reference_seeds": 1,
                                     "reference_max_episodes": REFERENCE_EPISODES})
    p = p.model_copy(update={"leader": lp, "evaluate": p.evaluate.model_copy(update={"trials": TRIALS})})
    out = {"capability": torch.backends.cpu.get_cpu_capability(), "jobs": {}}
    for config in (REFERENCE, "leaderboard", "zoo", "ppo"):
        steps = None if config == REFERENCE else int(JOB_STEPS[config] * steps_scale)
        jobs, _ = L.plan(p, [config] if config != REFERENCE else [], steps)
        job = [j for j in jobs if j.config == config][0]
        params.clear()
        t, cpu = time.perf_counter(), time.process_time()
        r = L.run_job(job)
        seconds, cpu = time.perf_counter() - t, time.process_time() - cpu
        out["jobs"][config] = {
            "outputs": _sha(json.dumps([r.steps, r.stopped, r.eval_returns]).encode()),
            "params": params.get("p", "-"), "env_steps": sum(r.steps),
            "ms_per_step": round(1e3 * r.train_seconds / max(1, sum(r.steps)), 4), "seconds": round(seconds, 2),
            # CPU time of the whole job (model, training, evaluation): steadier than wall time on a busy machine
            "cpu_ms_per_step": round(1e3 * cpu / max(1, sum(r.steps)), 4),
        }
    print(json.dumps(out))


def run_variant(name: str, raw: bool, steps_scale: float = 1.0) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in {k for v in VARIANTS.values() for k in v}}
    env.update(VARIANTS[name])
    cmd = [sys.executable, __file__, "--child", "--scale", str(steps_scale)] + (["--raw"] if raw else [])
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", action="store_true")
    ap.add_argument("--raw", action="store_true", help="without leader.pin_arithmetic()")
    ap.add_argument("--timing", action="store_true", help="time per step, raw and pinned, alternating")
    ap.add_argument("--scale", type=float, default=1.0, help="multiply the SB3 step budgets")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args()
    if a.child:
        child(a.raw, a.scale)
        return
    if a.timing:
        rows: dict[str, list[dict]] = {"raw": [], "pinned": []}
        for _ in range(a.rounds):  # alternate, so a drift of the shared machine hits both
            for mode in ("raw", "pinned"):
                rows[mode].append(run_variant("none", mode == "raw", a.scale)["jobs"])
                print(mode, {j: (v["ms_per_step"], v["cpu_ms_per_step"]) for j, v in rows[mode][-1].items()},
                      file=sys.stderr, flush=True)
        print("| job | raw ms/step (wall) | pinned | ratio | raw ms/step (CPU) | pinned | ratio |")
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
        for job in rows["raw"][0]:
            cells = []
            for key in ("ms_per_step", "cpu_ms_per_step"):
                r = min(x[job][key] for x in rows["raw"])
                q = min(x[job][key] for x in rows["pinned"])
                cells += [f"{r:.4f}", f"{q:.4f}", f"{q / r:.2f}x"]
            print(f"| {job} | " + " | ".join(cells) + " |")
        return
    base = None
    print(f"raw={a.raw} scale={a.scale}")
    print(f"{'variant':30s} {'capability':10s} " + " ".join(f"{j:>27s}" for j in ("reference", "leaderboard", "zoo", "ppo")))
    for name in a.variants.split(","):
        out = run_variant(name, a.raw, a.scale)
        base = base or out
        cells = []
        for job, v in out["jobs"].items():
            same = v["outputs"] == base["jobs"][job]["outputs"] and v["params"] == base["jobs"][job]["params"]
            cells.append(f"{v['outputs']}/{v['params'][:6]} {'=' if same else 'DIFF'}")
        print(f"{name:30s} {out['capability']:10s} " + " ".join(f"{c:>27s}" for c in cells), flush=True)
        print(name, {j: v["seconds"] for j, v in out["jobs"].items()}, file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
