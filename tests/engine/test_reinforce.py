"""The training engine: Eq. 3, Eq. 23, the environment, determinism, independence, resume."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from cpreplicate.engine import checkpoints, reinforce, shards, stops, update
from cpreplicate.engine import rows as rows_module
from cpreplicate.engine import streams as streams_module
from cpreplicate.engine.policy import logit_gap
from cpreplicate.dataio.config import TrainParams
from cpreplicate.errors import BadInput


def _files(out: Path) -> dict[str, bytes]:
    """Every output file that must be bit-reproducible (timing.json is the one exception)."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name != "timing.json"}


def _curve(out: Path, seed: int) -> list[int]:
    with open(out / "curves.csv") as fh:
        return [int(r["steps"]) for r in csv.DictReader(fh) if int(r["seed"]) == seed]


# ------------------------------------------------------------------ Eq. 3 and Eq. 23
def test_episode_returns_match_naive_loop_with_masking():
    rng = np.random.default_rng(0)
    lengths = [1, 5, 17, 40]
    mask = np.zeros((4, 40), dtype=bool)
    for i, n in enumerate(lengths):
        mask[i, :n] = True
    for gamma in (0.0, 0.5, 0.99, 1.0):
        got = update.episode_returns(mask, gamma, normalize=False)
        for i, n in enumerate(lengths):
            naive = [sum(gamma ** (k - t) for k in range(t, n)) for t in range(n)]
            np.testing.assert_allclose(got[i, :n], naive, rtol=1e-12)
            assert np.all(got[i, n:] == 0)  # nothing leaks past the end of an episode
        norm = update.episode_returns(mask, gamma, normalize=True)
        for i, n in enumerate(lengths):
            g = torch.tensor(got[i, :n])
            ref = (g - g.mean()) / ((g.std() if n > 1 else torch.tensor(0.0)) + update.EPS)
            np.testing.assert_allclose(norm[i, :n], ref.numpy(), rtol=1e-10, atol=1e-12)
    del rng


def _random_episodes(n: int, seed: int, dtype=np.float64) -> update.Episodes:
    streams = [streams_module.Streams.for_seed(seed + i) for i in range(n)]
    rows = np.stack([rows_module.initial_row(s.init_seed) for s in streams]).astype(np.float64)
    return rows, update.rollout(rows, streams, 0.0, np.dtype(dtype))


@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_gradient_equals_autograd_of_written_out_eq23(backend):
    rows, ep = _random_episodes(3, seed=11)
    returns = update.episode_returns(ep.mask, 0.95, normalize=True)
    grad = update.compute_gradient(backend, rows, ep, returns)
    for n in range(3):
        net = rows_module.make_policy().double()
        net.load_state_dict({k: torch.from_numpy(v).double() for k, v in rows_module.state_dict_of(rows[n]).items()})
        # the paper's Eq. 23, written out step by step: sum_t grad log pi(a_t|s_t) G_t
        objective = sum(
            torch.log_softmax(net(torch.from_numpy(ep.obs[n, t])), -1)[ep.actions[n, t]] * returns[n, t]
            for t in range(int(ep.lengths[n]))
        )
        net.zero_grad()
        (-objective).backward()
        want = torch.cat([p.grad.reshape(-1) for p in net.parameters()])
        got = torch.from_numpy(grad[n, : want.numel()])
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)
        assert np.all(grad[n, want.numel() :] == 0)  # the row's padding never moves


# ------------------------------------------------------------------ the environment
def test_rollout_replays_gymnasium_cartpole_v0_exactly():
    """The engine's episodes are gymnasium CartPole-v0 episodes: same resets (env seeded
    once with train_env_seed), same float32 observations, same lengths, given the actions."""
    seeds = [5, 6, 7]
    streams = [streams_module.Streams.for_seed(s) for s in seeds]
    rows = np.stack([rows_module.initial_row(s.init_seed) for s in streams])
    rows[1] *= 3  # a more decisive policy: long episodes, far from the reset state
    envs = [gym.make("CartPole-v0") for _ in seeds]
    obs = [env.reset(seed=streams_module.train_env_seed(s))[0] for env, s in zip(envs, seeds)]
    for episode in range(15):
        ep = update.rollout(rows, streams, 0.0, np.dtype("float32"))
        for n, env in enumerate(envs):
            o = obs[n] if episode == 0 else env.reset()[0]
            for t in range(int(ep.lengths[n])):
                assert np.array_equal(o, ep.obs[n, t]), (n, episode, t)
                o, _, terminated, truncated, _ = env.step(int(ep.actions[n, t]))
            assert terminated or truncated
            assert ep.lengths[n] == t + 1 and not ep.mask[n, t + 1 :].any() and ep.mask[n, : t + 1].all()


# ------------------------------------------------------------------ interchange format
def test_policy_pt_loads_into_plain_sequential_and_acts_like_the_engine(tmp_path):
    p = TrainParams(workers=1, max_episodes=5, stop="none", dropout=0.2)  # dropout must not shift keys
    reinforce.train(1.0, [0, 1], p, tmp_path)
    sd = torch.load(tmp_path / "seed-1" / "policy.pt", weights_only=True)
    net = nn.Sequential(nn.Linear(4, 128), nn.ReLU(), nn.Linear(128, 2))
    net.load_state_dict(sd)  # strict: exactly these keys and shapes
    assert all(v.dtype == torch.float32 for v in sd.values())
    obs = np.random.default_rng(0).uniform(-0.2, 0.2, size=(64, 4)).astype(np.float32)
    probs = torch.softmax(net(torch.from_numpy(obs)), -1)[:, 1].detach().numpy()
    params = {k: v.numpy()[None].repeat(64, axis=0) for k, v in sd.items()}
    gap = logit_gap(params, obs)
    np.testing.assert_allclose(1 / (1 + np.exp(-gap)), probs, rtol=1e-5)


# ------------------------------------------------------------------ determinism & independence
def test_same_command_twice_gives_identical_files(tmp_path):
    p = TrainParams(workers=1, max_episodes=60, stop="none")
    reinforce.train(0.99, [0, 1, 2], p, tmp_path / "a")
    reinforce.train(0.99, [0, 1, 2], p, tmp_path / "b")
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert a.keys() == b.keys() and len(a) == 5
    assert a == b


def test_seed_alone_equals_seed_inside_batch_over_300_episodes(tmp_path):
    p = TrainParams(workers=1, max_episodes=300, stop="none")
    reinforce.train(1.0, [3], p, tmp_path / "solo")
    reinforce.train(1.0, list(range(10)), p, tmp_path / "batch")
    assert _curve(tmp_path / "solo", 3) == _curve(tmp_path / "batch", 3)
    assert (tmp_path / "solo/seed-3/policy.pt").read_bytes() == (tmp_path / "batch/seed-3/policy.pt").read_bytes()
    # and the learners really are different from one another
    assert _curve(tmp_path / "batch", 3) != _curve(tmp_path / "batch", 4)


def test_stopped_learners_freeze_and_leave_the_batch(tmp_path):
    p = TrainParams(workers=1, max_episodes=400, stop="ema")
    summary = reinforce.train(1.0, list(range(6)), p, tmp_path)
    stopped = {s: v for s, v in summary["seeds"].items() if v["stopped"] == "ema"}
    assert stopped, "expected some seed to meet the ema rule within 400 episodes"
    for s, v in stopped.items():
        assert v["episodes"] == v["solved_ema"]  # stopped the episode the rule was met
    # a seed that stops early gets the same curve as when it is trained alone
    s = min(stopped, key=lambda k: stopped[k]["episodes"])
    reinforce.train(1.0, [int(s)], p, tmp_path / "alone")
    assert _curve(tmp_path / "alone", int(s)) == _curve(tmp_path, int(s))


def test_solve_rules():
    steps = [10] * 50 + [200] * 150
    assert stops.gym_solved_at(steps) == 48  # first i with mean(steps[i:i+100]) >= 195
    assert np.mean(steps[48:148]) >= 195 and np.mean(steps[47:147]) < 195
    assert stops.first_perfect(steps) == 51
    running, i = 10.0, 0
    for i, r in enumerate(steps, 1):
        running = 0.05 * r + 0.95 * running
        if running > 195:
            break
    assert stops.ema_solved_at(steps) == i
    assert stops.gym_solved_at([200] * 99) is None and stops.ema_solved_at([10] * 500) is None


# ------------------------------------------------------------------ resume
def test_interrupt_saves_checkpoint_and_resume_is_bit_identical(tmp_path, every_episode):
    p = TrainParams(workers=1, max_episodes=150, stop="none", checkpoint_every=40)
    reinforce.train(0.95, [0, 1, 2], p, tmp_path / "full")

    def interrupt_at_70(prog: shards.Progress) -> None:
        if prog.episode == 70:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(shards.Interrupted) as info:
        reinforce.train(0.95, [0, 1, 2], p, tmp_path / "cut", progress=interrupt_at_70)
    assert info.value.episode == 70 and checkpoints.checkpoint_path(tmp_path / "cut").exists()
    assert not (tmp_path / "cut" / "curves.csv").exists()  # nothing half-written
    reinforce.train(0.95, [0, 1, 2], p, tmp_path / "cut")
    assert _files(tmp_path / "cut") == _files(tmp_path / "full")
    assert not checkpoints.checkpoint_path(tmp_path / "cut").exists()


def test_checkpoint_of_another_config_is_kept_and_refused_until_fresh(tmp_path, every_episode):
    p = TrainParams(workers=1, max_episodes=60, stop="none", checkpoint_every=20)
    reinforce.train(1.0, [0], p, tmp_path / "ref")

    def stop_at_30(prog):
        if prog.episode == 30:
            signal.raise_signal(signal.SIGTERM)

    with pytest.raises(shards.Interrupted):
        reinforce.train(1.0, [0], p.model_copy(update={"lr": 0.02}), tmp_path / "x", progress=stop_at_30)
    ckpt = checkpoints.checkpoint_path(tmp_path / "x")
    kept = ckpt.read_bytes()
    # different lr: the interrupted run's checkpoint is neither resumed nor overwritten
    with pytest.raises(BadInput, match="another configuration") as info:
        reinforce.train(1.0, [0], p, tmp_path / "x")
    assert str(ckpt) in str(info.value) and "--fresh" in str(info.value) and "\n" not in str(info.value)
    assert ckpt.read_bytes() == kept and not (tmp_path / "x").exists()
    reinforce.train(1.0, [0], p, tmp_path / "x", fresh=True)  # asked to discard it: start afresh
    assert _files(tmp_path / "x") == _files(tmp_path / "ref")
    assert not ckpt.exists()


def _cli(*args: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cpreplicate", *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


KILLED_ARGS = ["train", "--gamma", "1.0", "--seeds", "0-3", "--max-episodes", "400", "--stop", "none",
               "--checkpoint-every", "25", "--out", "run"]  # fmt: skip


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    """The run of KILLED_ARGS, uninterrupted (one for both signals)."""
    cwd = tmp_path_factory.mktemp("uninterrupted")
    assert _cli(*KILLED_ARGS[:-1], "ref", cwd=cwd).wait(timeout=120) == 0
    return cwd / "ref"


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_cli_run_resumes_to_identical_files(tmp_path, sig, uninterrupted):
    args = KILLED_ARGS
    proc = _cli(*args, cwd=tmp_path)
    ckpt = checkpoints.checkpoint_path(tmp_path / "run")
    deadline = time.time() + 60
    while not ckpt.exists() and time.time() < deadline:
        time.sleep(0.05)
    assert ckpt.exists(), "no checkpoint appeared"
    os.kill(proc.pid, sig)
    rc = proc.wait(timeout=60)
    if sig == signal.SIGTERM:
        assert rc == 128 + sig and "run the same command again to resume" in proc.stderr.read().lower()
    else:
        assert rc == -signal.SIGKILL
    assert not (tmp_path / "run" / "curves.csv").exists()
    assert _cli(*args, cwd=tmp_path).wait(timeout=120) == 0
    assert _files(tmp_path / "run") == _files(uninterrupted)


# ------------------------------------------------------------------ numpy backend (Algorithm 1 by hand)
def test_numpy_backend_update_matches_torch_in_float64():
    rows, ep = _random_episodes(4, seed=21)
    returns = update.episode_returns(ep.mask, 0.99, normalize=True)
    g_torch = update.compute_gradient("torch", rows, ep, returns)
    g_numpy = update.compute_gradient("numpy", rows, ep, returns)
    np.testing.assert_allclose(g_numpy, g_torch, rtol=1e-10, atol=1e-10)
    stepped = []
    for g in (g_torch, g_numpy):
        opt = update.TorchOptimizer.start("adam", 1e-2, rows)
        opt.step(g)
        stepped.append(opt.param)
    np.testing.assert_allclose(stepped[0], stepped[1], rtol=1e-10, atol=1e-10)
    assert not np.array_equal(stepped[0], rows)  # the step did move the parameters


def test_numpy_backend_short_run_gives_the_same_curve(tmp_path):
    p = TrainParams(workers=1, max_episodes=80, stop="none", dtype="float64")
    reinforce.train(0.99, [0, 1], p, tmp_path / "torch")
    reinforce.train(0.99, [0, 1], p.model_copy(update={"backend": "numpy"}), tmp_path / "numpy")
    assert (tmp_path / "torch/curves.csv").read_bytes() == (tmp_path / "numpy/curves.csv").read_bytes()
    for s in (0, 1):
        a = torch.load(tmp_path / f"torch/seed-{s}/policy.pt", weights_only=True)
        b = torch.load(tmp_path / f"numpy/seed-{s}/policy.pt", weights_only=True)
        for k in a:
            torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6)
