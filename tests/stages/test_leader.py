"""The leader stage (SB3 DQN/PPO beside REINFORCE): determinism, Gym's rule, formats, bad input.

Tiny step budgets throughout; the stage's real budgets are params.yaml's."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cpreplicate.dataio import formats as F
from cpreplicate.task.cartpole import GYM_WINDOW
from cpreplicate.dataio.config import Params, TrainParams
from cpreplicate.errors import BadInput
from cpreplicate.stages.leader import REFERENCE, Job, _callback, plan, run_job, run_leader
from cpreplicate.dataio.rundata import read_leader
from cpreplicate.engine.stops import gym_solved_at

STEPS = 400


def tiny_params(**leader) -> Params:
    """All three configurations, 2 seeds, small enough to learn a little within STEPS:
    DQN updates from step 100 on, PPO in rollouts of 128 steps."""
    p = Params()
    lp = p.leader
    upd = {
        "n_seeds": 2, "workers": 1, "reference_seeds": 1, "reference_max_episodes": 8,
        "leaderboard": lp.leaderboard.model_copy(update={"total_timesteps": STEPS}),
        "zoo": lp.zoo.model_copy(update={"total_timesteps": STEPS, "learning_starts": 100, "train_freq": 64,
                                         "gradient_steps": 4}),
        "ppo": lp.ppo.model_copy(update={"total_timesteps": STEPS, "n_steps": 128, "batch_size": 64, "n_epochs": 2}),
        **leader,
    }
    return p.model_copy(update={"leader": lp.model_copy(update=upd),
                                "evaluate": p.evaluate.model_copy(update={"trials": 3})})


@pytest.fixture(scope="module")
def stage(tmp_path_factory) -> Path:
    """One stage run in two spawned worker processes (the stage's own layout)."""
    out = tmp_path_factory.mktemp("leader") / "data" / "leader"
    run_leader(tiny_params(workers=2), out)
    return out


@pytest.mark.slow
def test_stage_outputs_validate_against_the_shared_formats(stage):
    runs = read_leader(stage.parent)  # every file, validated and checked across files
    assert sorted(runs) == sorted(["leaderboard", "zoo", "ppo", REFERENCE])
    for name, r in runs.items():
        assert r.summary.config == name and r.summary.seed_ids() == ([0] if name == REFERENCE else [0, 1])
        assert r.timing is not None and r.timing.workers == 2 and r.timing.threads == 1
        for k, s in r.summary.seeds.items():
            steps = r.curves[int(k)]
            # the same summary REINFORCE writes, from the same functions
            assert s.solved_gym == gym_solved_at(steps) and s.env_steps == int(steps.sum())
            assert s.stopped == ("max_episodes" if name == REFERENCE else "max_steps")  # tiny budgets: censored
            if name != REFERENCE:
                assert s.env_steps <= STEPS
            assert np.all(np.diff(r.wall[int(k)]) >= 0)
        if name == REFERENCE:
            assert r.evaluation is None and r.summary.budget_unit == "episodes"
        else:
            ev = r.evaluation
            assert list(ev.modes) == ["greedy"] and ev.trials == 3 and ev.gamma == r.summary.gamma
            assert set(ev.modes["greedy"].per_seed) == set(r.summary.seeds)
    assert runs["leaderboard"].summary.hyperparameters["net_arch"] == [16, 16]
    assert runs["leaderboard"].summary.hyperparameters["buffer_size"] == 1000
    assert "22e3ff2450fd92033f7f032915e1f64894a09584" in runs["zoo"].summary.source
    assert not list(stage.parent.glob(".*.tmp"))  # the staging directory was renamed into place


@pytest.mark.slow
def test_a_short_sb3_run_is_deterministic_for_a_fixed_seed(stage, tmp_path):
    """The same seeds again, in this process instead of two workers: identical curves,
    summaries and evaluations (only timing.json and wall.csv may differ)."""
    again = tmp_path / "leader"
    run_leader(tiny_params(workers=1), again)
    for name in ("leaderboard", "zoo", "ppo"):
        for f in (F.SUMMARY_NAME, F.CURVES_NAME, F.EVAL_NAME):
            assert (stage / name / f).read_bytes() == (again / name / f).read_bytes(), (name, f)
    # and a different seed is a different run
    jobs, _ = plan(tiny_params())
    job = next(j for j in jobs if j.config == "zoo" and j.seed == 0)
    other = run_job(Job(job.config, 5, job.hyper, job.trials, job.eval_seed))
    assert other.steps != run_job(job).steps


@pytest.mark.slow
def test_evaluation_uses_reinforces_environment_seeds(stage):
    from cpreplicate.engine.trials import ENV_SEED_DERIVATION

    ev = json.loads((stage / "zoo" / F.EVAL_NAME).read_text())
    assert ev["env_seeds"] == ENV_SEED_DERIVATION and ev["seed"] == Params().evaluate.seed


def _feed(cb, steps: list[int]) -> list[int]:
    """Play a crafted curve through the stop callback, as SB3 would call it at each episode's end."""
    seen = []
    cb.num_timesteps = 0
    for s in steps:
        cb.num_timesteps += s
        cb.locals = {"infos": [{"episode": {"l": s, "r": float(s), "t": 0.0}}]}
        seen.append(s)
        if not cb._on_step():
            break
    return seen


@pytest.mark.parametrize("curve, solved", [
    ([10] * 30 + [200] * 100 + [10] * 5, 28),  # window 28: 2 * 10 + 98 * 200 = 19,620
    ([195] * 100, 0),  # exactly 195 on average meets the rule
    ([194] * 150, None),
    ([180] * 50 + [200] * 200, 25),  # window i sums 19,000 + 20 i: exactly 195.0 at i = 25
    ([10] * 60 + [200] * 96 + [100] * 4 + [200] * 200, 59),  # 10 + 96 * 200 + 3 * 100 = 19,510
])
def test_episode_counting_matches_gyms_rule_on_crafted_curves(curve, solved, monkeypatch):
    assert gym_solved_at(curve) == solved
    cb = _callback(10**9, 0.0)
    seen = _feed(cb, curve)
    # the run stops at the end of the episode that completes the first window >= 195
    assert cb.solved == (solved is not None)
    assert len(seen) == (solved + GYM_WINDOW if solved is not None else len(curve))
    assert gym_solved_at(cb.steps) == solved
    # the reference REINFORCE loop applies the same rule
    import cpreplicate.engine.reference as ref

    monkeypatch.setattr(ref, "reference_episodes", lambda *a, **k: (s for s in curve))
    steps, elapsed, _ = ref.reference_until_solved(max_episodes=len(curve))
    assert steps == seen and len(elapsed) == len(steps)


def test_step_budget_censors_a_run():
    cb = _callback(250, 0.0)
    seen = _feed(cb, [100] * 10)
    assert len(seen) == 3 and not cb.solved


runner = CliRunner()
POOL = len(TrainParams().seeds)  # the default train.seeds the leader takes its seeds from


@pytest.mark.parametrize("args, needle", [
    (["--configs", "dqn"], "unknown configuration 'dqn'"),
    (["--configs", "zoo,zoo"], "more than once"),
    (["--steps", "0"], "--steps 0"),
    (["--steps", "-5"], "--steps -5"),
    (["--n-seeds", str(POOL + 1)], f"train.seeds has only {POOL}"),
    (["--workers", "0"], "--workers"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(args, needle, tmp_path, monkeypatch):
    from cpreplicate.cli import app

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    r = runner.invoke(app, ["leader", "--out", str(out), *args])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_bad_budget_in_params_yaml_is_one_line(tmp_path, monkeypatch):
    from cpreplicate.cli import app

    monkeypatch.chdir(tmp_path)
    (tmp_path / "params.yaml").write_text("leader:\n  zoo:\n    total_timesteps: 0\n")
    r = runner.invoke(app, ["leader", "--out", "out"])
    assert r.exit_code == 2 and "leader.zoo.total_timesteps" in r.stderr and not (tmp_path / "out").exists()
    with pytest.raises(BadInput, match="unknown configuration"):
        plan(Params(), configs=["ppo", "a2c"])


@pytest.mark.slow
def test_algorithms_figure_reads_the_stage_outputs(stage, make_data, tmp_path):
    from cpreplicate.stages.figures import render_figures

    data = make_data(learn_at={1.0: 40})
    shutil.copytree(stage, data / "leader")
    render_figures(data, tmp_path / "figs", allow_partial=True)
    manifest = F.load(F.FigureManifest, tmp_path / "figs" / F.MANIFEST_NAME)
    assert "algorithms" in [f.name for f in manifest.figures]
    assert (tmp_path / "figs" / "algorithms.png").stat().st_size > 1000


@pytest.mark.slow
def test_leaderboard_setups_q_values_stay_within_their_bound():
    """With rewards of 1 and gamma 0.99 no policy is worth more than 1 / (1 - gamma) = 100
    from any state, so a Q-network estimating more has diverged. The leaderboard setup's
    target network was once copied every 100 steps, and its Q-values passed 400 by step
    5,000 (and 1e5 by the end) in every seed, so it never learned; at the default interval
    they stay below the bound."""
    import torch

    from cpreplicate.stages.leader import make_model

    hyper = Params().leader.leaderboard.model_dump()
    torch.set_num_threads(1)
    model = make_model("leaderboard", hyper, 0)
    model.learn(total_timesteps=5_000)
    buf = model.replay_buffer
    obs = torch.as_tensor(buf.observations[: buf.size()].reshape(-1, 4))
    with torch.no_grad():
        q_max = float(model.q_net(obs).max())
    assert q_max <= 1 / (1 - hyper["gamma"]), q_max


# ---------------------------------------------------------------- interrupt and resume
class _FlagAfter:
    """An InterruptFlag stand-in raised (as by SIGINT) once `n` runs have finished."""

    def __init__(self) -> None:
        self.signum = None

    @property
    def raised(self) -> bool:
        return self.signum is not None


def _interrupt_after(n: int):
    flag = _FlagAfter()

    def progress(r, done, total):
        if done >= n:
            flag.signum = 2

    return flag, progress


RESUMED_SAME = (F.SUMMARY_NAME, F.CURVES_NAME, F.EVAL_NAME)  # timing.json and wall.csv are wall times


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_interrupted_stage_keeps_finished_runs_and_resumes_to_the_same_files(workers, stage, tmp_path):
    from cpreplicate.dataio.files import work_dir
    from cpreplicate.stages.leader import LeaderInterrupted

    out = tmp_path / "data" / "leader"
    flag, progress = _interrupt_after(2)
    with pytest.raises(LeaderInterrupted) as exc:
        run_leader(tiny_params(workers=workers), out, progress=progress, interrupt=flag)
    assert exc.value.exit_code == 130 and "runs finished and are kept in" in str(exc.value)
    assert not out.exists()  # nothing of the stage's outputs yet
    kept = sorted(p.name for p in work_dir(out).iterdir())
    assert len(kept) == exc.value.kept >= 2

    calls = []  # the runs made (a worker's run_job cannot be patched from here: progress counts them)
    run_leader(tiny_params(workers=1), out, progress=lambda r, done, total: calls.append((r.config, r.seed)))
    assert len(calls) == 7 - len(kept)  # 2 seeds x 3 configs + 1 reference seed; the kept ones not rerun
    assert not work_dir(out).exists()
    for config in ("leaderboard", "zoo", "ppo"):
        for name in RESUMED_SAME:
            assert (out / config / name).read_bytes() == (stage / config / name).read_bytes(), (config, name)


@pytest.mark.slow
def test_two_ray_nodes_write_the_files_of_local_workers(stage, tmp_path, on_ray_cluster, monkeypatch):
    import ray

    from cpreplicate.engine import jobs

    on_ray, calls = jobs._on_ray, []
    monkeypatch.setattr(jobs, "_on_ray", lambda fn, js, *a: calls.append(len(js)) or on_ray(fn, js, *a))
    out = tmp_path / "data" / "leader"
    run_leader(tiny_params(workers=2, executor="ray"), out)
    assert calls == [7]  # every run a Ray task: 2 seeds x 3 configurations, 1 reference seed
    assert not ray.is_initialized()  # the stage connected, and disconnected
    for config in ("leaderboard", "zoo", "ppo", REFERENCE):
        names = sorted(p.name for p in (stage / config).iterdir())
        assert sorted(p.name for p in (out / config).iterdir()) == names
        for name in set(names) - {F.TIMING_NAME, F.WALL_NAME}:  # wall times differ
            assert (out / config / name).read_bytes() == (stage / config / name).read_bytes(), (config, name)


def test_kept_run_of_other_settings_is_rerun_and_a_damaged_one_is_refused(tmp_path):
    from cpreplicate.dataio.files import work_dir
    from cpreplicate.stages.leader import keep_result, kept_result, plan

    jobs, _ = plan(tiny_params())
    work = work_dir(tmp_path / "leader")
    result = run_job(jobs[0])
    keep_result(work, jobs[0], result)
    assert kept_result(work, jobs[0]) == result
    other = Job(jobs[0].config, jobs[0].seed, {**jobs[0].hyper, "max_episodes": 9}, 0, jobs[0].eval_seed)
    assert kept_result(work, other) is None
    path = next(work.iterdir())
    path.write_text(path.read_text()[:-40])
    with pytest.raises(BadInput, match=r"not a finished leader run .*--fresh"):
        kept_result(work, jobs[0])


@pytest.mark.slow
def test_ctrl_c_ends_the_stage_in_one_line_and_the_same_command_resumes(tmp_path):
    """The real thing: SIGINT to the CLI while two spawned workers train."""
    import signal
    import subprocess
    import sys

    import yaml

    p = tiny_params(workers=2)
    p = p.model_copy(update={"leader": p.leader.model_copy(update={
        "leaderboard": p.leader.leaderboard.model_copy(update={"total_timesteps": 4_000})})})
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(p.model_dump(mode="json")))
    out = tmp_path / "data" / "leader"
    cmd = [str(Path(sys.executable).parent / "cpreplicate"), "leader", "--params", str(params), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:  # the first finished run
        if line.startswith("leader 1/"):
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert [ln for ln in err.splitlines() if ln and not ln.startswith("leader ")] == [
        ln for ln in err.splitlines() if "interrupted by signal 2" in ln and "Run the same command again" in ln]
    kept = list((tmp_path / "data" / ".leader.ckpt").iterdir())
    assert not out.exists() and kept
    # the same stage resumes (in one worker, to spare a second start-up of two)
    calls = []
    run_leader(p, out, workers=1, progress=lambda r, done, total: calls.append(r))
    assert len(calls) == 7 - len(kept)
    assert (out / "leaderboard" / F.SUMMARY_NAME).exists() and not (tmp_path / "data" / ".leader.ckpt").exists()


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


@pytest.mark.slow
def test_workers_die_with_a_killed_driver(tmp_path):
    """kill -9 of the stage's process must not leave its workers training on as orphans
    (they would burn both cores for up to a minute, under the wall times of a rerun)."""
    import signal
    import subprocess
    import sys
    import time

    import yaml

    p = tiny_params(workers=2, configs=["leaderboard"], n_seeds=1)
    p = p.model_copy(update={"leader": p.leader.model_copy(update={
        "leaderboard": p.leader.leaderboard.model_copy(update={"total_timesteps": 50_000})})})  # ~25 s
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(p.model_dump(mode="json")))
    cmd = [str(Path(sys.executable).parent / "cpreplicate"), "leader", "--params", str(params),
           "--out", str(tmp_path / "leader")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:  # the reference run is done; the DQN run is under way
        if line.startswith("leader 1/"):
            break
    workers = [k for k in _children(proc.pid) if "python" in Path(f"/proc/{k}/cmdline").read_text()]
    assert workers
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(Path(f"/proc/{w}").exists() for w in workers):
        time.sleep(0.1)
    alive = [w for w in workers if Path(f"/proc/{w}").exists()]
    for w in alive:  # clean up before failing
        os.kill(w, signal.SIGKILL)
    assert not alive


def test_a_leader_run_leaves_nothing_in_the_temp_dir(tmp_path, monkeypatch):
    """Issue 22: SB3's learn() configured its logger with configure(), which makes an empty
    $TMPDIR/SB3-<timestamp> directory per run (76 after one CI run)."""
    import tempfile

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setattr(tempfile, "tempdir", None)  # gettempdir() reads TMPDIR again
    assert tempfile.gettempdir() == str(tmp)
    jobs, _ = plan(tiny_params())
    for config in ("leaderboard", "ppo"):
        job = next(j for j in jobs if j.config == config and j.seed == 0)
        run_job(Job(job.config, job.seed, {**job.hyper, "total_timesteps": 200}, 1, job.eval_seed))
    # torch may make its one per-user cache directory (torchinductor_USER, reused by every
    # later run); nothing else, and no directory per run
    assert [p.name for p in tmp.iterdir() if not p.name.startswith("torchinductor_")] == []
