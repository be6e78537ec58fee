"""Fuzzing the commands: whatever the inputs, an outcome is what the README promises.

Hypothesis generates params files, policy files, checkpoints (valid SHA-256 over mutated
contents, and damaged bytes), edits to summary.json, eval files and curves.csv, and command
lines. Every outcome must be either exit 0 with outputs that pass their schema (read back
through formats and rundata, as the next stage would), or exit 1/2 with exactly one line on
stderr; each command runs under a memory limit (RLIMIT_AS, a few GiB above what the test
process already maps) and a time bound, and nothing outside its declared outputs changes.

The suite runs a bounded number of examples (profile "ci", about a minute in all);
`python3 tasks.py fuzz` runs the "fuzz" profile (HYPOTHESIS_PROFILE=fuzz), many more.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import os
import resource
import shutil
import time
import zipfile
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from conftest import write_synthetic_data
from cpreplicate.dataio import formats as F
from cpreplicate.engine import batch, checkpoints, reinforce, shards
from cpreplicate.engine.backprop import PARAM_SHAPES
from cpreplicate.cli import app
from cpreplicate.dataio.config import TrainParams
from cpreplicate.dataio.rundata import RunData

_COMMON = dict(deadline=None, derandomize=False, database=None,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                      HealthCheck.data_too_large, HealthCheck.filter_too_much])
settings.register_profile("ci", max_examples=8, **_COMMON)
settings.register_profile("fuzz", max_examples=int(os.environ.get("FUZZ_EXAMPLES", "300")), **_COMMON)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

MEMORY_HEADROOM = 3 << 30  # bytes of address space a command may add to the test process's
TIME_LIMIT = 60.0  # seconds per command (the slowest here takes a few)


# --- the harness -------------------------------------------------------------------------


def _mapped_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")


@contextlib.contextmanager
def memory_limit(headroom: int = MEMORY_HEADROOM):
    """RLIMIT_AS at what the process maps now plus `headroom`, restored afterwards (a soft
    limit may be raised again up to the hard one)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = _mapped_bytes() + headroom
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def run_cli(root: Path, args: list[str], outputs: tuple[str, ...]):
    """Run `cpreplicate ARGS` in `root` under the limits; check the promise about the
    outcome and that only paths under `outputs` (relative to root) changed. Returns the result."""
    before = _tree(root)
    old = os.getcwd()
    os.chdir(root)
    started = time.monotonic()
    try:
        with memory_limit():
            result = CliRunner().invoke(app, args)
    finally:
        os.chdir(old)
    took = time.monotonic() - started
    assert took < TIME_LIMIT, (args, took)
    assert result.exception is None or isinstance(result.exception, SystemExit), (args, repr(result.exception))
    assert result.exit_code in (0, 1, 2), (args, result.exit_code, result.output)
    if result.exit_code != 0:
        lines = result.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("Error: "), (args, result.stderr)
    event(f"exit {result.exit_code}" + (f": {result.stderr[:60]}" if result.exit_code else ""))
    after = _tree(root)
    changed = {p for p in set(before) | set(after) if before.get(p) != after.get(p)}
    stray = [p for p in changed if not any(p == o or p.startswith(o.rstrip("/") + "/") for o in outputs)]
    assert not stray, (args, stray)
    return result


# --- values ------------------------------------------------------------------------------

_ints = st.one_of(st.integers(-3, 300), st.integers(), st.sampled_from([0, 1, 2**31, 2**32, 2**63, 10**30, 10**4000]))
_floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1e-3, 0.5, 1.0, 1e300]))
_scalars = st.one_of(st.none(), st.booleans(), _ints, _floats, st.text(max_size=30))
_values = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                         st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                       max_leaves=12)


# --- params files ------------------------------------------------------------------------

_KEYS = {"train": list(TrainParams.model_fields), "evaluate": ["trials", "mode", "seed"],
         "baseline": ["controllers", "trials", "seed"], "figures": ["window"], "report": ["confidence"],
         "leader": ["workers", "n_seeds", "configs"], "sensitivity": ["seeds", "max_episodes", "cells"]}
_YAML_BITS = ["[", "]", "{", "}", ":", "- ", "&a ", "*a", "!!", "'", '"', "\n", "  ", "010", "1:30", "off", "yes",
              "~", "1e-3", ".inf", "0x10", "<<: ", "#", "\t", "?", "|", ">"]


def _yaml_scalar(v) -> str:
    return json.dumps(v) if not isinstance(v, float) or v == v and abs(v) != float("inf") else repr(v)


@st.composite
def params_texts(draw) -> str:
    if draw(st.booleans()):  # structured: known blocks and keys, random values
        lines = []
        for block in draw(st.lists(st.sampled_from(sorted(_KEYS)), max_size=3, unique=True)):
            lines.append(f"{block}:")
            for key in draw(st.lists(st.sampled_from(_KEYS[block]), max_size=3)):  # repeats: duplicate keys
                value = draw(st.one_of(_values, st.sampled_from(["010", "1:30", "off", "1e-3", "[010]", "*a", "&a 1"])))
                text = value if isinstance(value, str) and draw(st.booleans()) else json.dumps(value, default=str)
                lines.append(f"  {key}: {text}")
        return "\n".join(lines) + "\n"
    return "".join(draw(st.lists(st.one_of(st.sampled_from(_YAML_BITS), st.text(max_size=5)), max_size=60)))


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("policy") / "p.pt"
    torch.save({k: 0.1 * torch.ones(s) for k, s in PARAM_SHAPES.items()}, path)
    return path


@given(text=params_texts())
def test_fuzz_params_files(text, tmp_path_factory, policy_file):
    root = tmp_path_factory.mktemp("params")
    (root / "params.yaml").write_text(text, encoding="utf-8")
    shutil.copy(policy_file, root / "p.pt")
    r = run_cli(root, ["evaluate", "--policy", "p.pt", "--trials", "2", "--mode", "greedy", "--out", "ev.json"],
                ("ev.json", ".ev.json"))
    if r.exit_code == 0:
        F.load(F.EvalSingle, root / "ev.json")


# --- policy files ------------------------------------------------------------------------

_DTYPES = [torch.float32, torch.float64, torch.float16, torch.int64, torch.bool, torch.complex64]


@st.composite
def policy_blobs(draw) -> bytes:
    kind = draw(st.sampled_from(["state_dict", "bytes", "deflated", "truncated"]))
    if kind == "bytes":
        return draw(st.binary(max_size=2000))
    sd = {}
    for key, shape in PARAM_SHAPES.items():
        how = draw(st.sampled_from(["ok", "ok", "ok", "dtype", "shape", "view", "transposed", "meta", "nan", "other"]))
        t = torch.full(shape, 0.1)
        if how == "dtype":
            t = torch.zeros(shape, dtype=draw(st.sampled_from(_DTYPES)))
        elif how == "shape":
            t = torch.zeros(draw(st.lists(st.integers(0, 6), max_size=3)))
        elif how == "view":
            t = torch.zeros(t.numel() * draw(st.integers(2, 64)))[: t.numel()].view(shape)
        elif how == "transposed" and len(shape) == 2:
            t = torch.zeros(shape[::-1]).t()
        elif how == "meta":
            t = torch.empty(shape, device="meta")
        elif how == "nan":
            t = t.clone()
            t.view(-1)[0] = draw(st.sampled_from([float("nan"), float("inf")]))
        elif how == "other":
            t = draw(_values)
        if draw(st.integers(0, 9)) > 0:  # sometimes a key is missing
            sd[key] = t
    if draw(st.booleans()):
        sd[draw(st.text(max_size=6))] = draw(_values)
    buf = io.BytesIO()
    torch.save(sd, buf)
    data = buf.getvalue()
    if kind == "deflated":
        out = io.BytesIO()
        with zipfile.ZipFile(io.BytesIO(data)) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
            for info in zin.infolist():
                zout.writestr(info.filename, zin.read(info.filename))
        data = out.getvalue()
    if kind == "truncated":
        data = data[: draw(st.integers(0, len(data)))]
    return data


@given(blob=policy_blobs())
def test_fuzz_policy_files(blob, tmp_path_factory):
    root = tmp_path_factory.mktemp("policy")
    (root / "p.pt").write_bytes(blob)
    r = run_cli(root, ["evaluate", "--policy", "p.pt", "--trials", "2", "--out", "ev.json"], ("ev.json", ".ev.json"))
    if r.exit_code == 0:
        F.load(F.EvalSingle, root / "ev.json")


# --- checkpoints -------------------------------------------------------------------------

CKPT_PARAMS = ["--gamma", "0.99", "--seeds", "0-2", "--max-episodes", "12", "--stop", "none", "--workers", "1",
               "--checkpoint-every", "500", "--out", "run"]


@pytest.fixture(scope="module")
def checkpoint_blob(tmp_path_factory) -> dict:
    """A real checkpoint's payload: CKPT_PARAMS interrupted at episode 5."""
    import signal

    out = tmp_path_factory.mktemp("ckpt") / "run"

    def stop(prog):
        if prog.episode == 5:
            signal.raise_signal(signal.SIGINT)

    with pytest.MonkeyPatch.context() as mp, pytest.raises(shards.Interrupted):
        mp.setattr(batch, "BLOCK_EPISODES", 1)  # a report after every episode
        reinforce.train(0.99, [0, 1, 2], TrainParams(workers=1, max_episodes=12, stop="none"), out, progress=stop)
    data = checkpoints.checkpoint_path(out).read_bytes()
    return torch.load(io.BytesIO(data[len(checkpoints.CHECKPOINT_MAGIC) + 65 :]), weights_only=True)


def _paths(obj, prefix=()):
    """Every (path, value) of a nested checkpoint blob."""
    yield prefix, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


def _set(obj, path, value):
    for k in path[:-1]:
        obj = obj[k]
    obj[path[-1]] = value


_tensor_values = st.one_of(
    st.builds(lambda n: torch.zeros(n), st.integers(0, 5)),
    st.builds(lambda n: torch.zeros(n, dtype=torch.int16), st.integers(0, 5)),
    st.just(torch.empty(3, device="meta")),
    st.just(torch.zeros(1 << 12)[:4]),
)


@given(data=st.data())
def test_fuzz_checkpoints(data, checkpoint_blob, tmp_path_factory):
    root = tmp_path_factory.mktemp("ckpt")
    blob = copy.deepcopy(checkpoint_blob)
    paths = [p for p, _ in _paths(blob) if p]
    for _ in range(data.draw(st.integers(0, 3))):
        path = data.draw(st.sampled_from(paths))
        with contextlib.suppress(KeyError, IndexError, TypeError):
            _set(blob, path, data.draw(st.one_of(_values, _tensor_values)))
    # torch.save, not training's writer (cpreplicate.dataio.torchfile, plain data and arrays only):
    # a hostile file holds whatever torch can write, meta tensors and large views among it
    buf = io.BytesIO()
    torch.save(blob, buf)
    payload = checkpoints.CHECKPOINT_MAGIC + hashlib.sha256(buf.getvalue()).hexdigest().encode() + b"\n" + buf.getvalue()
    if data.draw(st.integers(0, 5)) == 5:  # damaged bytes: the checksum catches them
        at = data.draw(st.integers(0, len(payload) - 1))
        payload = payload[:at] + bytes([payload[at] ^ data.draw(st.integers(1, 255))]) + payload[at + 1 :]
    (root / ".run.ckpt").write_bytes(payload)
    r = run_cli(root, ["train", *CKPT_PARAMS], ("run", ".run.ckpt", ".run.shards.ckpt"))
    if r.exit_code == 0:
        run = RunData(root)
        summary = F.load(F.TrainSummary, root / "run" / F.SUMMARY_NAME)
        curves = F.read_curves(root / "run" / F.CURVES_NAME, {int(k): v.episodes for k, v in summary.seeds.items()})
        from cpreplicate.dataio.rundirs import check_curves, check_seed_dirs
        from cpreplicate.engine.policy import load_policy

        check_curves(root / "run" / F.CURVES_NAME, summary, curves)
        for p in check_seed_dirs(root / "run", summary, require_policies=True).values():
            load_policy(p)
        assert run.root == root


# --- edits to a data tree ----------------------------------------------------------------


@pytest.fixture(scope="module")
def data_tree(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("tree")
    write_synthetic_data(root / "data", seeds=(0, 1, 2))
    from conftest import REPO

    (root / "paper" / "templates").mkdir(parents=True)
    shutil.copy(REPO / "paper" / "published.yaml", root / "paper" / "published.yaml")
    for t in (REPO / "paper" / "templates").glob("*.j2"):
        shutil.copy(t, root / "paper" / "templates" / t.name)
    return root


def _json_edit(data, draw):
    """A random value at a random place; or a number nudged (what an edit by hand looks
    like: a derived number that no longer follows); or nothing (the file only reformatted)."""
    paths = [p for p, _ in _paths(data) if p]
    path = draw(st.sampled_from(paths))
    how = draw(st.sampled_from(["value", "nudge", "none"]))
    if how == "value":
        _set(data, path, draw(_values))
    elif how == "nudge":
        numbers = [(p, v) for p, v in _paths(data) if p and isinstance(v, (int, float)) and not isinstance(v, bool)]
        if numbers:
            p, v = draw(st.sampled_from(numbers))
            _set(data, p, type(v)(v + draw(st.sampled_from([-1, 1, 0.5, -0.001]))) if isinstance(v, float) else v + 1)
    return data


@given(data=st.data())
def test_fuzz_edits_to_summary_eval_and_curves(data, data_tree, tmp_path_factory):
    root = tmp_path_factory.mktemp("edit")
    shutil.copytree(data_tree, root, dirs_exist_ok=True)
    target = data.draw(st.sampled_from(["train/gamma-1.0/summary.json", "eval/gamma-1.0.json", "eval/gamma-0.5.json",
                                        "train/gamma-1.0/curves.csv", "train/gamma-0.5/summary.json",
                                        "baseline/paper/metrics.json"]))
    path = root / "data" / target
    if path.suffix == ".json":
        doc = json.loads(path.read_text())
        for _ in range(data.draw(st.integers(1, 3))):
            doc = _json_edit(doc, data.draw)
        path.write_text(json.dumps(doc, allow_nan=True, indent=data.draw(st.sampled_from([None, 2]))))
    else:
        lines = path.read_text().split("\n")
        i = data.draw(st.integers(0, len(lines) - 1))
        lines[i] = data.draw(st.one_of(st.text(max_size=20), st.builds(
            lambda s, e, v: f"{s},{e},{v}", st.integers(-1, 3), st.integers(-1, 400), st.integers(-1, 300))))
        path.write_text("\n".join(lines))
    r = run_cli(root, ["report", "--data-dir", "data", "--paper-dir", "paper"],
                ("paper/report.md", "paper/report.tex", "paper/.report.md", "paper/.report.tex"))
    if r.exit_code == 0:
        assert (root / "paper" / "report.md").is_file() and (root / "paper" / "report.tex").is_file()
        RunData(root / "data").check_all()  # what the report vouched for reads back


# --- command lines -----------------------------------------------------------------------

_numbers = st.one_of(st.integers(-5, 20).map(str), st.integers().map(str), st.sampled_from(
    ["0", "1e10", "1e23", "99999999999999999999999", "9" * 5000, "-0", "+3", "1_000", "\u0663", "nan", "inf", "0x10", ""]))
_seed_specs = st.one_of(_numbers, st.builds(lambda a, b: f"{a}-{b}", _numbers, _numbers),
                        st.lists(st.integers(0, 4).map(str), max_size=4).map(",".join))
# Valid thread and worker counts other than 1 would change this process for the tests
# after it (torch's thread pool) or start worker processes: only their refusals are fuzzed.
_outside = st.sampled_from(["0", "-1", "257", "100000", "1e3", "x", "99999999999999999999999", "1"])
_OPTIONS = {
    "train": {"--seeds": _seed_specs, "--seed": _numbers, "--threads": _outside, "--workers": _outside,
              "--lr": _numbers, "--checkpoint-every": _numbers, "--gamma": _numbers, "--dropout": _numbers},
    "evaluate": {"--trials": _numbers, "--seed": _numbers, "--mode": st.sampled_from(["sample", "greedy", "both", "x"])},
    "baseline": {"--trials": _numbers, "--seed": _numbers, "--controller": st.sampled_from(["lqr", "paper", "pid"])},
    "gradcheck": {"--seed": st.sampled_from(["-1", "4294967296", "1e23", "9" * 5000, "x", "99999999999999999999999",
                                             "0"])},
}
# appended after the fuzzed options (the last occurrence wins), so a valid command stays small
_BOUNDS = {"train": ["--gamma", "0.9", "--max-episodes", "2", "--out", "run"],
           "evaluate": ["--policy", "p.pt", "--out", "ev.json"], "baseline": ["--out", "b", "--controller", "lqr"],
           "gradcheck": ["--episodes", "1"]}
_FIRST = {"train": ["--gamma", "0.9"], "evaluate": [], "baseline": [], "gradcheck": []}


@pytest.mark.slow
@given(data=st.data())
def test_fuzz_command_lines(data, tmp_path_factory, policy_file):
    root = tmp_path_factory.mktemp("cli")
    shutil.copy(policy_file, root / "p.pt")
    command = data.draw(st.sampled_from(sorted(_OPTIONS)))
    args = [command, *_FIRST[command]]
    for opt in data.draw(st.lists(st.sampled_from(sorted(_OPTIONS[command])), min_size=1, max_size=3)):
        args += [opt, data.draw(_OPTIONS[command][opt])]
    bounds = _BOUNDS[command]
    if command == "evaluate" and "--trials" in args:  # the fuzzed trials are the point; keep them small if valid
        args += ["--mode", "greedy"]
    if command == "train" and "--seeds" in args and "--seed" in args:
        pass  # "give --seeds or --seed, not both": one line
    r = run_cli(root, [*args, *bounds], ("run", ".run.ckpt", ".run.shards.ckpt", "ev.json", ".ev.json", "b", ".b"))
    if r.exit_code == 0:
        if command == "train":
            s = F.load(F.TrainSummary, root / "run" / F.SUMMARY_NAME)
            curves = F.read_curves(root / "run" / F.CURVES_NAME, {int(k): v.episodes for k, v in s.seeds.items()})
            from cpreplicate.dataio.rundirs import check_curves

            check_curves(root / "run" / F.CURVES_NAME, s, curves)
        elif command == "evaluate":
            F.load(F.EvalSingle, root / "ev.json")
        elif command == "baseline":
            m = F.load(F.BaselineMetrics, root / "b" / F.METRICS_NAME)
            F.read_returns(root / "b" / F.RETURNS_NAME, m.trials)
