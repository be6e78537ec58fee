"""The schema (cpreplicate.dataio.formats), its documentation, and the readers that apply it."""

from __future__ import annotations

import functools
import hashlib
import json
import re
import shutil

import numpy as np
import pytest

from conftest import REPO
from cpreplicate.errors import BadInput

DOCS = (REPO / "docs" / "formats.md").read_text()


def _doc_tables() -> dict[str, set[str]]:
    """Model name -> the field names of the first table under a heading naming it (`Model`)."""
    out: dict[str, set[str]] = {}
    model, rows = None, None
    for line in DOCS.splitlines() + [""]:
        m = re.match(r"#+ .*\(`(\w+)`\)\s*$", line)
        if m:
            model, rows = m.group(1), None
            continue
        if model and line.startswith("|"):
            rows = [] if rows is None else rows
            rows.append(line)
        elif model and rows is not None:
            out[model] = {re.match(r"\|\s*`([^`]+)`", r).group(1) for r in rows[2:]}
            model, rows = None, None
    return out


def test_docs_describe_exactly_the_schema():
    from cpreplicate.dataio import formats as F

    tables = _doc_tables()
    for model in F.MODELS:
        assert model.__name__ in tables, f"docs/formats.md has no table for {model.__name__}"
        assert tables[model.__name__] == set(model.model_fields), model.__name__
        for name, field in model.model_fields.items():
            assert field.description, f"{model.__name__}.{name} has no docstring"
    assert set(tables) == {m.__name__ for m in F.MODELS}
    for header in (F.CURVES_HEADER, F.RETURNS_HEADER, F.PLOTS_HEADER):
        assert f"`{','.join(header)}`" in DOCS
    for value in F.STOPPED:
        assert f'"{value}"' in DOCS
    assert "formats.py" in DOCS


def test_models_are_strict_and_closed():
    from pydantic import ValidationError

    from cpreplicate.dataio import formats as F

    stops = {"gym": 103, "ema": None, "ema-2017": None, "perfect-100": None}
    good = {"episodes": 103, "solved_gym": 3, "solved_ema": None, "first_perfect": 90, "env_steps": 9000,
            "stopped": "gym", "stops": stops}
    F.TrainSeed.model_validate(good)
    F.TrainSeed.model_validate({**good, "stopped": "diverged"})
    for bad_stops in ({**stops, "gym": 102},  # must be solved_gym + 100
                      {**stops, "ema": 50},  # must equal solved_ema
                      {**stops, "perfect-100": 104},  # after the last episode
                      {k: v for k, v in stops.items() if k != "ema-2017"}, {**stops, "other": 1}):
        with pytest.raises(ValidationError):
            F.TrainSeed.model_validate({**good, "stops": bad_stops})
    with pytest.raises(ValidationError):  # stopped by a rule that fired earlier than the last episode
        F.TrainSeed.model_validate({**good, "episodes": 120})
    with pytest.raises(ValidationError):  # stopped "all" before every rule fired
        F.TrainSeed.model_validate({**good, "stopped": "all"})
    for bad in ({**good, "episodes": True}, {**good, "episodes": "120"}, {**good, "stopped": "nan"},
                {**good, "extra": 1}, {k: v for k, v in good.items() if k != "solved_ema"},
                {**good, "solved_gym": 50},  # 50 + 100 > 120 episodes
                {**good, "env_steps": 120 * 201}, {**good, "stopped": "gym", "solved_gym": None}):
        with pytest.raises(ValidationError):
            F.TrainSeed.model_validate(bad)
    with pytest.raises(ValidationError):
        F.Timing.model_validate({"wall_seconds": float("nan"), "threads": 1})
    with pytest.raises(ValidationError):
        F.Timing.model_validate({"wall_seconds": 3.0, "threads": 1, "per_seed_wall_seconds": {}})


def test_synthetic_tree_reads_back(synthetic_data):
    from cpreplicate.dataio.rundata import RunData

    run = RunData(synthetic_data)
    assert run.gammas() == [1.0, 0.5, 0.1]
    for g in run.gammas():
        assert sorted(run.curves(g)) == run.summary(g).seed_ids() == [0, 1, 2]
        assert run.timing(g).threads == 1
    assert run.evaluation(0.1) is None and run.evaluation(1.0).trials == 100
    assert run.baseline("paper").returns.size == run.baseline("paper").metrics.trials


def _summary(data, g="gamma-1.0"):
    path = data / "train" / g / "summary.json"
    return path, json.loads(path.read_text())


def test_summary_with_a_field_the_engine_never_writes_is_an_error(synthetic_data):
    """The old fixture wrote summary.json `timing`; the engine writes timing.json instead."""
    from cpreplicate.dataio.rundata import RunData

    path, s = _summary(synthetic_data)
    s["timing"] = {"wall_seconds": 1.0, "per_seed_wall_seconds": {"0": 1.0}}
    path.write_text(json.dumps(s))
    with pytest.raises(BadInput, match=r"summary\.json.*timing"):
        RunData(synthetic_data).summary(1.0)


@pytest.mark.parametrize("cut", ["line", "inside-line"])
def test_cut_curves_csv_is_an_error_not_fewer_seeds(make_data, cut):
    """A curves.csv cut at a line boundary used to read as fewer seeds (5 instead of 10)."""
    from cpreplicate.dataio.rundata import RunData

    data = make_data(seeds=tuple(range(10)), learn_at={1.0: 40})
    path = data / "train" / "gamma-1.0" / "curves.csv"
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    if cut == "line":
        path.write_text("".join(lines[: len(lines) // 2]))
        match = r"curves\.csv: seed \d has \d+ episodes, summary\.json says \d+"
    else:
        path.write_text(text[:-2])  # "...,200\n" -> "...,20": still a number, but no newline
        match = r"curves\.csv: the last line .* does not end in a newline"
    with pytest.raises(BadInput, match=match):
        RunData(data).curves(1.0)


@pytest.mark.parametrize("edit, match", [
    (lambda rows: rows[:1] + [rows[2], rows[1]] + rows[3:], "expected 1"),  # episodes out of order
    (lambda rows: rows[:1] + ["0,1,201"] + rows[2:], "steps 201 is outside 1..200"),
    (lambda rows: rows[:1] + ["0,1,0"] + rows[2:], "steps 0 is outside 1..200"),
    (lambda rows: rows[:1] + ["0,1,5.0"] + rows[2:], "not 3 comma-separated integers"),
    (lambda rows: ["seed,episode,return"] + rows[1:], "header must be seed,episode,steps"),
    (lambda rows: rows + ["9,1,10"], "seed 9 is not in summary.json"),
    (lambda rows: rows[:1] + ["0,1,13"] + rows[2:] if rows[1] != "0,1,13" else rows[:1] + ["0,1,14"] + rows[2:],
     "steps sum to"),
])
def test_curves_csv_rules(synthetic_data, edit, match):
    from cpreplicate.dataio.rundata import RunData

    path = synthetic_data / "train" / "gamma-1.0" / "curves.csv"
    path.write_text("\n".join(edit(path.read_text().splitlines())) + "\n")
    with pytest.raises(BadInput, match=match):
        RunData(synthetic_data).curves(1.0)


def test_returns_csv_checked_against_metrics(synthetic_data):
    from cpreplicate.dataio.rundata import RunData

    path = synthetic_data / "baseline" / "paper" / "returns.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:51]))
    with pytest.raises(BadInput, match=r"returns\.csv: 50 trials, metrics\.json says 100"):
        RunData(synthetic_data).baseline("paper")


def test_eval_file_checked_against_its_run(synthetic_data):
    """An eval file of another (older, larger) run of the gamma is an error, not data."""
    from cpreplicate.dataio.rundata import RunData

    path = synthetic_data / "eval" / "gamma-1.0.json"
    ev = json.loads(path.read_text())
    for mode in ev["modes"].values():
        mode["per_seed"]["7"] = mode["per_seed"]["0"]
        mode["across_seeds"]["n"] = 4
    path.write_text(json.dumps(ev))
    with pytest.raises(BadInput, match=r"gamma-1\.0\.json: modes\.\w+ evaluates seeds 0, 1, 2, 7 but .*lists 0, 1, 2"):
        RunData(synthetic_data).evaluation(1.0)
    del ev["modes"]["sample"]["per_seed"]["0"]["stopped"]
    path.write_text(json.dumps(ev))
    with pytest.raises(BadInput, match=r"gamma-1\.0\.json: not a valid EvalRun .*stopped: Field required"):
        RunData(synthetic_data).evaluation(1.0)


def test_names_of_the_tree_are_checked(synthetic_data):
    from cpreplicate.dataio.rundata import RunData

    shutil.copytree(synthetic_data / "train" / "gamma-1.0", synthetic_data / "train" / "gamma-1")
    with pytest.raises(BadInput, match=r"gamma-1: .*must be gamma-1\.0"):
        RunData(synthetic_data)
    shutil.rmtree(synthetic_data / "train" / "gamma-1")
    (synthetic_data / "train" / "gamma-1.0" / "seed-5").mkdir()
    with pytest.raises(BadInput, match=r"seed-5: not a seed of .*summary\.json \(its seeds: 0, 1, 2\)"):
        RunData(synthetic_data).summary(1.0)


def test_report_refuses_a_cut_curves_file(make_data, paper_dir, tmp_path):
    from cpreplicate.stages.report import render_report

    data = make_data(seeds=tuple(range(10)))
    path = data / "train" / "gamma-0.5" / "curves.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[: len(lines) // 2]))
    with pytest.raises(BadInput, match=r"gamma-0\.5/curves\.csv: seed"):
        render_report(data, paper_dir, None, allow_partial=True)
    assert not (paper_dir / "report.md").exists()


def _edit_json(path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def _seed0(d):
    return d["seeds"]["0"]


@pytest.mark.parametrize("edit, match", [
    # issue 19: first_perfect 1 was accepted where curves.csv gives a later episode
    (lambda d: _seed0(d).update(first_perfect=1), "first_perfect is 1, its curve gives"),
    (lambda d: (_seed0(d).update(solved_ema=5), _seed0(d)["stops"].update(ema=5)), "solved_ema is 5"),
    (lambda d: _seed0(d)["stops"].update({"ema-2017": 1}), "stops is"),
])
def test_summary_numbers_are_checked_against_the_curves(synthetic_data, edit, match):
    from cpreplicate.dataio.rundata import RunData

    _edit_json(synthetic_data / "train" / "gamma-1.0" / "summary.json", edit)
    with pytest.raises(BadInput, match=match) as err:
        run = RunData(synthetic_data)
        run.summary(1.0), run.curves(1.0)
    assert "\n" not in str(err.value)


def _mode(d, m="sample"):
    return d["modes"][m]


@pytest.mark.parametrize("edit, match", [
    # issue 19: printed as "199.00 [60.20, 160.60]", a mean outside its own CI
    (lambda d: _mode(d)["across_seeds"].update(mean=199.0), "across_seeds.mean 199.0 is not what"),
    (lambda d: _mode(d)["across_seeds"].update(median=1.5), "across_seeds.median"),
    (lambda d: _mode(d)["across_seeds"].update(iqm=1.5), "across_seeds.iqm"),
    (lambda d: _mode(d)["across_seeds"].update(ci95=[0.0, 1.0]), r"ci95 \[0.0, 1.0\] is impossible"),
    (lambda d: _mode(d)["across_seeds"].update(ci95=[_mode(d)["across_seeds"]["mean"] + 1, 200.0]), "impossible"),
    # issue 19: a per-seed mean of 199 with returns averaging less moved the Page-test medians
    (lambda d: _mode(d)["per_seed"]["0"].update(mean=199.0), "mean 199.0 is not what its returns give"),
    (lambda d: _mode(d)["per_seed"]["1"].update(std=0.5), "std 0.5 is not what its returns give"),
    (lambda d: _mode(d)["per_seed"]["1"].update(perfect_fraction=0.5), "perfect_fraction 0.5"),
    (lambda d: _mode(d)["per_seed"]["1"].update(min=1.0), "min 1.0"),
])
def test_eval_numbers_are_checked_against_what_they_derive_from(make_data, edit, match):
    from cpreplicate.dataio.rundata import RunData

    data = make_data(eval_means={1.0: 120.0}, seeds=(0, 1, 2, 3))
    path = data / "eval" / "gamma-1.0.json"
    RunData(data).evaluation(1.0)  # as written: consistent
    _edit_json(path, edit)
    with pytest.raises(BadInput, match=match) as err:
        RunData(data).evaluation(1.0)
    assert "gamma-1.0.json" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.update(mean=d["mean"] + 1), "mean .* is not what returns.csv gives"),
    (lambda d: d.update(gym_error=0.0), "gym_error"),
    (lambda d: d.update(solved=not d["solved"]), "solved"),
])
def test_baseline_metrics_are_checked_against_returns(synthetic_data, edit, match):
    from cpreplicate.dataio.rundata import RunData

    _edit_json(synthetic_data / "baseline" / "paper" / "metrics.json", edit)
    with pytest.raises(BadInput, match=match):
        RunData(synthetic_data).baseline("paper")


def test_rule_episodes_from_a_curve_are_the_training_engines():
    """rundata's recomputation and reinforce's RuleState / gym_solved_at agree on curves
    around every threshold."""
    from cpreplicate.engine.stops import ema_solved_at, first_perfect, gym_solved_at, stop_episodes
    from cpreplicate.dataio.rundirs import derived_from_curve

    rng = np.random.default_rng(0)
    curves = [np.full(150, 200), np.full(99, 200), np.array([195] * 100), np.array([194] * 99 + [295 - 100]),
              np.concatenate([rng.integers(1, 201, 300), np.full(120, 200)])]
    curves += [np.clip(rng.integers(150, 260, 400), 1, 200) for _ in range(20)]
    for c in curves:
        got = derived_from_curve(c)
        assert got["solved_gym"] == gym_solved_at(c) and got["solved_ema"] == ema_solved_at(c)
        assert got["first_perfect"] == first_perfect(c) and got["stops"] == stop_episodes(c)


@pytest.mark.parametrize("text", ["[" * 20_000 + "]" * 20_000, '{"a":' * 20_000 + "1" + "}" * 20_000])
def test_deeply_nested_json_is_one_line(synthetic_data, text):
    """Issue 19: a RecursionError traceback before."""
    from cpreplicate.dataio.rundata import RunData

    (synthetic_data / "eval" / "gamma-1.0.json").write_text(text)
    with pytest.raises(BadInput, match=r"gamma-1\.0\.json: cannot read JSON \(nested too deep\)"):
        RunData(synthetic_data).evaluation(1.0)


# --- training checkpoints: a valid SHA-256 over the wrong structure ----------------------


def _interrupted_payload(out, backend: str):
    """The payload of a real checkpoint, saved at episode 6 of 3 learners (adam)."""
    import signal

    import torch

    from cpreplicate.engine import batch, checkpoints, reinforce, shards
    from cpreplicate.dataio.config import TrainParams

    def stop(prog):
        if prog.episode == 6:
            signal.raise_signal(signal.SIGINT)

    with pytest.MonkeyPatch.context() as mp, pytest.raises(shards.Interrupted):
        mp.setattr(batch, "BLOCK_EPISODES", 1)  # a report after every episode
        reinforce.train(0.99, [0, 1, 2], TrainParams(workers=1, max_episodes=20, stop="none", backend=backend), out, progress=stop)
    data = checkpoints.checkpoint_path(out).read_bytes()
    return torch.load(__import__("io").BytesIO(data[len(checkpoints.CHECKPOINT_MAGIC) + 65:]), weights_only=True)


@pytest.fixture(scope="module")
def interrupted_blob(tmp_path_factory):
    """A checkpoint of the default (compiled) backend: its optimizer state is compiled.Optimizer's."""
    return _interrupted_payload(tmp_path_factory.mktemp("ckpt") / "run", "compiled")


@pytest.fixture(scope="module")
def interrupted_torch_blob(tmp_path_factory):
    """A checkpoint of the torch backend: its optimizer state is torch.optim.Adam's."""
    return _interrupted_payload(tmp_path_factory.mktemp("ckpt-torch") / "run", "torch")


def _as_arrays(blob):
    """A torch.load'ed blob as training holds it, tensors as numpy arrays (torch.save, then
    read back by torchfile.loads as a resume reads it)."""
    import io

    import torch

    from cpreplicate.dataio import torchfile

    buf = io.BytesIO()
    torch.save(blob, buf)
    return torchfile.loads(buf.getvalue())


def _meta(t):
    import torch

    return torch.empty(t.shape, dtype=t.dtype, device="meta")


def _big_view(t):
    import torch

    return torch.zeros(t.numel() * 64, dtype=t.dtype)[: t.numel()].view(t.shape)


_CKPT_EDITS = {
    # issue 19: train exited 0 and wrote policy.pt files holding no data
    "meta final_rows": lambda b: b["batch"].update(final_rows=_meta(b["batch"]["final_rows"])),
    "view of a larger storage": lambda b: b["batch"].update(final_rows=_big_view(b["batch"]["final_rows"])),
    "final_rows wrong shape": lambda b: b["batch"].update(final_rows=b["batch"]["final_rows"][:, :5].clone()),
    "param a string": lambda b: b["batch"]["groups"][0].update(param="x"),
    "no learners": lambda b: b["batch"].update(learners=[]),
    "float lengths": lambda b: b["batch"]["curves"].update(lengths=b["batch"]["curves"]["lengths"].double()),
    "episode a string": lambda b: b["batch"].update(episode="30"),
    "finished a number": lambda b: b.update(finished=5),
    "plan of strings": lambda b: b.update(plan=["3"]),
    "compiled moment misshapen": lambda b: b["batch"]["groups"][0]["state"].update(
        exp_avg=b["batch"]["groups"][0]["state"]["exp_avg"][:1].clone()),
    "compiled step negative": lambda b: b["batch"]["groups"][0]["state"].update(step=-1),
    "compiled second moment negative": lambda b: b["batch"]["groups"][0]["state"].update(
        exp_avg_sq=-b["batch"]["groups"][0]["state"]["exp_avg_sq"] - 1),
    "stream state empty": lambda b: b["batch"]["learners"][0]["streams"]["env"].update(state={}),
    "unknown rule fired": lambda b: b["batch"]["learners"][0]["rules"].update(fired={"never": 3}),
    # the torch backend's torch.optim state
    "torch: adam state misshapen": lambda b: b["batch"]["groups"][0]["state"]["state"][0].update(
        exp_avg=b["batch"]["groups"][0]["state"]["state"][0]["exp_avg"][:1].clone()),
    "torch: adam lr a tensor": lambda b: b["batch"]["groups"][0]["state"]["param_groups"][0].update(
        lr=__import__("torch").zeros(0)),  # found by test_fuzz
    "torch: adam betas of three": lambda b: b["batch"]["groups"][0]["state"]["param_groups"][0].update(betas=(0.9, 0.9, 0.9)),
    "tensor in config": lambda b: b["config"].update(gamma=__import__("torch").zeros(0)),  # found by test_fuzz
    "deep nesting": lambda b: b["config"].update(x=functools.reduce(lambda a, _: [a], range(100), 0)),
}


@pytest.mark.parametrize("edit", sorted(_CKPT_EDITS))
def test_a_checkpoint_of_the_wrong_structure_is_corrupt_in_one_line(interrupted_blob, interrupted_torch_blob, edit, tmp_path):
    """Issue 19: TypeError / RuntimeError tracebacks, or policies without data, before."""
    import copy
    import io

    import torch

    from cpreplicate.engine import checkpoints, reinforce
    from cpreplicate.dataio.config import TrainParams

    backend = "torch" if edit.startswith("torch:") else "compiled"
    blob = copy.deepcopy(interrupted_torch_blob if backend == "torch" else interrupted_blob)
    _CKPT_EDITS[edit](blob)
    out = tmp_path / "run"
    buf = io.BytesIO()
    torch.save(blob, buf)
    ckpt = checkpoints.checkpoint_path(out)
    ckpt.write_bytes(checkpoints.CHECKPOINT_MAGIC + hashlib.sha256(buf.getvalue()).hexdigest().encode() + b"\n" + buf.getvalue())
    with pytest.raises(BadInput) as err:
        reinforce.train(0.99, [0, 1, 2], TrainParams(workers=1, max_episodes=20, stop="none", backend=backend), out)
    msg = str(err.value)
    assert f"checkpoint {ckpt} is corrupt" in msg and "--fresh" in msg and "\n" not in msg, msg
    assert not out.exists()


def test_a_checkpoint_payload_that_unpacks_beyond_its_size_is_refused(interrupted_blob, tmp_path):
    import io
    import zipfile

    import torch

    from cpreplicate.engine import checkpoints

    buf = io.BytesIO()
    torch.save(interrupted_blob, buf)
    packed = io.BytesIO()
    with zipfile.ZipFile(buf) as zin, zipfile.ZipFile(packed, "w", compression=zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info.filename, zin.read(info.filename))
    payload = packed.getvalue()
    data = checkpoints.CHECKPOINT_MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload
    with pytest.raises(BadInput, match="is compressed"):
        checkpoints.parse_checkpoint(tmp_path / "x.ckpt", data)
    # the real one, as training writes it (its tensors as numpy arrays), passes
    F_ok = checkpoints.parse_checkpoint(tmp_path / "x.ckpt", checkpoints.checkpoint_bytes(_as_arrays(interrupted_blob)))
    assert F_ok["batch"]["episode"] == 6


def test_a_checkpoints_stop_rules_must_be_its_curves(interrupted_blob, tmp_path):
    """A learner's saved rule state that its curve does not give (e.g. ema-2017 fired) would
    resume into a summary.json whose stops curves.csv contradicts."""
    import copy

    from cpreplicate.engine import checkpoints

    blob = copy.deepcopy(interrupted_blob)
    blob["batch"]["learners"][1]["rules"]["fired"] = {"ema-2017": 2}
    with pytest.raises(BadInput, match=r"learners\[1\]\.rules\.fired is not what"):
        checkpoints.parse_checkpoint(tmp_path / "x.ckpt", checkpoints.checkpoint_bytes(_as_arrays(blob)))
