"""Evaluation: which seeds, what a policy file may hold, and its random streams."""

from __future__ import annotations

import json
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import REPO
from cpreplicate.engine.backprop import PARAM_SHAPES
from cpreplicate.errors import BadInput
from cpreplicate.stages.evaluate import evaluate_run, evaluate_single
from cpreplicate.engine.policy import load_policy
from cpreplicate.engine.trials import evaluate_policy

TRIALS = 3  # random-ish policies end their episodes in ~10-60 steps: fast


def _state_dict(seed: int = 0, dtype=torch.float32) -> dict:
    g = torch.Generator().manual_seed(seed)
    return {k: (0.1 * torch.randn(shape, generator=g)).to(dtype) for k, shape in PARAM_SHAPES.items()}


def _add_policies(train_dir: Path, seeds) -> None:
    for s in seeds:
        (train_dir / f"seed-{s}").mkdir(parents=True, exist_ok=True)
        torch.save(_state_dict(s), train_dir / f"seed-{s}" / "policy.pt")


@pytest.fixture
def run_dir(make_data) -> Path:
    """A training run of seeds 0 and 1 (synthetic summary and curves, small real policies)."""
    d = make_data(seeds=(0, 1), learn_at={1.0: 40}) / "train" / "gamma-1.0"
    _add_policies(d, (0, 1))
    return d


# --- item 3: the seeds are summary.json's ----------------------------------------------


def test_leftover_seed_dir_of_an_older_run_is_an_error(run_dir, tmp_path):
    """Retraining with fewer seeds into an old directory must not average over both runs."""
    _add_policies(run_dir, (2, 3))
    with pytest.raises(BadInput, match=r"seed-2: not a seed of .*summary\.json \(its seeds: 0, 1\)"):
        evaluate_run(run_dir, 1.0, trials=TRIALS, mode="greedy", out=tmp_path / "ev.json")
    assert not (tmp_path / "ev.json").exists()


def test_evaluation_needs_summary_json(run_dir, tmp_path):
    (run_dir / "summary.json").unlink()
    with pytest.raises(BadInput, match=r"gamma-1\.0/summary\.json: not found"):
        evaluate_run(run_dir, 1.0, trials=TRIALS, mode="greedy", out=tmp_path / "ev.json")


def test_listed_seed_without_policy_is_an_error(run_dir, tmp_path):
    import shutil

    shutil.rmtree(run_dir / "seed-1")
    with pytest.raises(BadInput, match=r"seed-1/policy\.pt: not found, but .*summary\.json lists seed 1"):
        evaluate_run(run_dir, 1.0, trials=TRIALS, mode="greedy", out=tmp_path / "ev.json")


def test_gamma_must_be_the_runs(run_dir):
    with pytest.raises(BadInput, match=r"gamma 1\.0, but gamma 0\.5 was asked for"):
        evaluate_run(run_dir, 0.5, trials=TRIALS, mode="greedy")


# --- item 5: the eval file says which seeds diverged -----------------------------------


def test_eval_file_records_each_seeds_training_stop(run_dir, tmp_path):
    path = run_dir / "summary.json"
    s = json.loads(path.read_text())
    s["seeds"]["1"]["stopped"] = "diverged"
    path.write_text(json.dumps(s))
    evaluate_run(run_dir, 1.0, trials=TRIALS, mode="both", out=tmp_path / "ev.json")
    ev = json.loads((tmp_path / "ev.json").read_text())
    for mode in ("sample", "greedy"):
        per = ev["modes"][mode]["per_seed"]
        assert per["1"]["stopped"] == "diverged" and per["0"]["stopped"] == s["seeds"]["0"]["stopped"]
        assert ev["modes"][mode]["across_seeds"]["n"] == 2  # a diverged learner is a result: evaluated


# --- item 12: what a policy file may hold ----------------------------------------------


def _bad(sd: dict, key: str, value) -> dict:
    return {**sd, key: value}


@pytest.mark.parametrize("key, value, match", [
    ("0.bias", [0.0] * 128, "0.bias is a list"),
    ("0.weight", torch.zeros(128, 4, dtype=torch.int64), "0.weight is a torch.strided torch.int64 tensor"),
    ("2.weight", torch.zeros(2, 128, dtype=torch.complex64), "2.weight is a torch.strided torch.complex64 tensor"),
    ("2.bias", torch.tensor([0.0, float("nan")]), "2.bias holds non-finite values"),
    ("0.bias", torch.full((128,), float("inf")), "0.bias holds non-finite values"),
    ("2.bias", torch.zeros(3), r"2.bias has shape \(3,\), expected \(2,\)"),
])
def test_bad_policy_values_are_one_line_errors(tmp_path, key, value, match):
    path = tmp_path / "policy.pt"
    torch.save(_bad(_state_dict(), key, value), path)
    with pytest.raises(BadInput, match=match) as err:
        evaluate_single(path, trials=TRIALS)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_float64_policy_is_fine(tmp_path):
    path = tmp_path / "policy.pt"
    torch.save(_state_dict(dtype=torch.float64), path)
    assert load_policy(path)["0.weight"].dtype == np.float64


class _Exploit:
    marker = ""

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.mark.parametrize("how", ["torch.save", "pickle"])
def test_pickle_with_code_is_refused_without_running_it(tmp_path, how):
    marker = tmp_path / "pwned"
    _Exploit.marker = str(marker)
    path = tmp_path / "policy.pt"
    blob = {**_state_dict(), "0.bias": _Exploit()}
    if how == "torch.save":
        torch.save(blob, path)
    else:
        path.write_bytes(pickle.dumps(blob, protocol=2))
    with pytest.raises(BadInput, match="not a readable torch state_dict") as err:
        load_policy(path)
    assert not marker.exists()
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def _deflated(path: Path) -> None:
    """Rewrite torch.save's zip with every entry deflated, as a zip bomb would be."""
    import io
    import zipfile

    raw = path.read_bytes()
    with zipfile.ZipFile(io.BytesIO(raw)) as zin, zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info.filename, zin.read(info.filename))


@pytest.mark.parametrize("make, match", [
    # issue 19: a 1 MB file holding a 1 GiB storage behind a (128, 4) view evaluated at 1.4 GB RSS
    (lambda sd: {**sd, "0.weight": torch.zeros(1 << 16)[:512].view(128, 4)}, "stored in 262144 bytes"),
    (lambda sd: {**sd, "0.weight": torch.zeros(1 << 16)[1000:1512].view(128, 4)}, "stored in 262144 bytes"),
    (lambda sd: {**sd, "0.weight": torch.zeros(4, 128).t()}, "not contiguous"),
    (lambda sd: {k: torch.empty(v.shape, device="meta") for k, v in sd.items()}, "meta device"),  # a traceback
])
def test_policy_storage_must_be_exactly_its_tensors(tmp_path, make, match):
    path = tmp_path / "policy.pt"
    torch.save(make(_state_dict()), path)
    with pytest.raises(BadInput, match=match) as err:
        load_policy(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_zip_bomb_policy_is_refused_before_it_unpacks(tmp_path):
    path = tmp_path / "policy.pt"
    torch.save({**_state_dict(), "0.weight": torch.zeros(1 << 24)[:512].view(128, 4)}, path)  # 64 MiB of zeros
    _deflated(path)
    assert path.stat().st_size < 1 << 20
    with pytest.raises(BadInput, match="is compressed"):
        load_policy(path)
    path.write_bytes(b"\0" * ((1 << 20) + 1))
    with pytest.raises(BadInput, match="larger than"):
        load_policy(path)


# --- item 21: the environment and sampling streams are independent ---------------------


def test_environment_and_sampler_streams_share_no_seed_words(monkeypatch):
    """Each SeedSequence evaluation builds (for one learner) must be a distinct stream: the
    sampler used to be SeedSequence([S, s, 1]), the very sequence trial 1's env seed came from."""
    made: list[np.random.SeedSequence] = []
    real = np.random.SeedSequence

    class Recording(real):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            if sys._getframe(1).f_code.co_filename.endswith("trials.py"):  # not gymnasium's own
                made.append(self)

    monkeypatch.setattr(np.random, "SeedSequence", Recording)
    params = load_policy_from(_state_dict())
    evaluate_policy(params, 4, "sample", 7, 3)
    keys = [(tuple(np.atleast_1d(q.entropy).tolist()), tuple(q.spawn_key)) for q in made]
    assert len(keys) == 5  # four trials' environments and one sampler
    assert len(set(keys)) == len(keys), keys
    states = [tuple(q.generate_state(4).tolist()) for q in made]
    assert len(set(states)) == len(states)


def load_policy_from(sd: dict) -> dict:
    return {k: v.detach().to(torch.float64).numpy()[None] for k, v in sd.items()}


def test_seed_derivation_is_documented_everywhere():
    import cpreplicate.engine.trials as E

    for text in (E.__doc__, E.ENV_SEED_DERIVATION, (REPO / "docs" / "formats.md").read_text()):
        assert "spawn_key=(0, i)" in text and "spawn_key=(1,)" in text
    assert E.env_seed_sequence(0, 1, 2).spawn_key == (0, 2) and E.sampler_seed_sequence(0, 1).spawn_key == (1,)
    assert E.eval_env_seed(0, 1, 2) % 2 == 1


def test_evaluation_is_deterministic(run_dir, tmp_path):
    a = evaluate_run(run_dir, 1.0, trials=TRIALS, mode="both", out=tmp_path / "a.json")
    b = evaluate_run(run_dir, 1.0, trials=TRIALS, mode="both", out=tmp_path / "b.json")
    assert a == b and (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    from cpreplicate.dataio import formats as F

    assert F.load(F.EvalRun, tmp_path / "a.json").modes["greedy"].across_seeds.n == 2
    single = evaluate_single(run_dir / "seed-0" / "policy.pt", trials=TRIALS, out=tmp_path / "one.json")
    assert F.load(F.EvalSingle, tmp_path / "one.json").modes["greedy"].returns == single["modes"]["greedy"]["returns"]
