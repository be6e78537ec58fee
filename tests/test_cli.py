"""The CLI: one command per stage, thin wrappers, one-line errors with exit code 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cpreplicate import __version__
from cpreplicate.cli import app, parse_seeds
from cpreplicate.dataio.config import gamma_dirname
from cpreplicate.errors import BadInput

from conftest import assert_usage_error

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, list(args))


def test_help_lists_one_command_per_stage_and_version():
    out = run("--help").output
    for cmd in ("baseline", "train", "evaluate", "figures", "report", "gradcheck"):
        assert cmd in out
    r = run("--version")
    assert r.exit_code == 0 and __version__ in r.output


def test_parse_seeds():
    assert parse_seeds("0-9") == list(range(10))
    assert parse_seeds("0,3,7") == [0, 3, 7]
    assert parse_seeds("5,0-2") == [0, 1, 2, 5]
    for bad in ("", "a", "1-", "-1", "3-1", "1,,2", "1.5", "0-2,5,1", "1_0", "\u00b2", "\u0663"):
        with pytest.raises(BadInput, match="--seeds"):
            parse_seeds(bad)


def test_gamma_dir_names_follow_params_spelling():
    assert [gamma_dirname(g) for g in (1, 1.0, 0.99, 0.25, 0.1)] == [
        "gamma-1.0", "gamma-1.0", "gamma-0.99", "gamma-0.25", "gamma-0.1",
    ]  # fmt: skip


@pytest.mark.parametrize(
    "args, needles",
    [
        (["baseline", "--trials", "0"], ["--trials", "greater than or equal to 1", "got 0"]),
        (["baseline", "--seed", "-1"], ["--seed", "greater than or equal to 0", "got -1"]),
        (["baseline", "--controller", "pid"], ["'pid'", "'paper', 'pole-and-cart', 'lqr'"]),
        (["baseline", "--out", "x"], ["--out needs --controller"]),
        (["train", "--gamma", "1.5"], ["1.5", "[0, 1]"]),
        (["train", "--gamma", "-0.1"], ["-0.1", "[0, 1]"]),
        (["train", "--gamma", "nan"], ["nan", "[0, 1]"]),
        (["train", "--gamma", "1", "--lr", "0"], ["--lr", "greater than 0"]),
        (["train", "--gamma", "1", "--lr", "inf"], ["--lr", "finite number", "inf"]),
        (["train", "--gamma", "1", "--lr", "nan"], ["--lr", "finite number", "nan"]),
        (["train", "--gamma", "1", "--dropout", "nan"], ["--dropout", "finite number"]),
        (["train", "--gamma", "1", "--seeds", "0-x"], ["--seeds '0-x'", "'0-9'"]),
        (["train", "--gamma", "1", "--seeds", "0,3,0"], ["--seeds '0,3,0'", "more than once: 0;"]),
        (["train", "--gamma", "1", "--seeds", "0-3,2"], ["more than once: 2;"]),
        (["train", "--gamma", "1", "--seeds", "0-99999999999"], ["100000000000 seeds", "at most 10000"]),
        (["train", "--gamma", "1", "--seeds", "\u00b2"], ["--seeds '\u00b2'", "malformed"]),  # superscript two
        (["train", "--gamma", "1", "--seeds", "\u0663"], ["--seeds '\u0663'", "malformed"]),  # Arabic-Indic three
        (["train", "--gamma", "\u0661"], ["--gamma", "ASCII"]),
        (["train", "--gamma", "1", "--seed", "\u0663"], ["--seed", "ASCII"]),
        (["train", "--gamma", "1", "--max-episodes", "0"], ["--max-episodes", "greater than or equal to 1"]),
        (["train", "--gamma", "1", "--max-episodes", "1.5"], ["--max-episodes", "'1.5' is not an integer"]),
        (["train", "--gamma", "1", "--stop", "never"], ["--stop", "'never'", "'gym', 'ema', 'ema-2017', 'perfect-100', 'none', 'all'"]),
        (["train", "--gamma", "1", "--params", "nowhere.yaml"], ["--params nowhere.yaml", "does not exist"]),
        (["train", "--gamma", "1", "--bogus"], ["No such option: --bogus", "train --help lists the options"]),
        (["train"], ["Missing option '--gamma'"]),
        (["evaluate", "--gamma", "0.33"], ["0.33", "train.gammas"]),
        (["evaluate", "--gamma", "1.0", "--trials", "0"], ["--trials", "greater than or equal to 1"]),
        (["evaluate", "--gamma", "1.0", "--mode", "best"], ["--mode", "'best'", "'sample', 'greedy', 'both'"]),
        (["evaluate", "--policy", "nowhere/policy.pt"], ["nowhere/policy.pt", "does not exist"]),
        (["gradcheck", "--episodes", "0"], ["episodes", ">= 1"]),
        (["figures", "--window", "0"], ["--window", "greater than or equal to 1"]),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(args, needles, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert_usage_error(run(*args), *needles)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "yaml_text, needles",
    [
        ("train:\n  lr: fast\n", ["train.lr", "'fast'"]),
        ("train:\n  learning_rate: 0.1\n", ["unknown key", "train.learning_rate"]),
        ("evaluate:\n  trials: [1, 2]\n", ["evaluate.trials"]),
        ("train:\n  gammas: [1.0, 2.0]\n", ["train.gammas", "2.0"]),
        ("train: [\n", ["not valid YAML"]),
        ("train:\n  max_episodes: true\n", ["train.max_episodes", "valid integer", "True"]),
        ("train:\n  lr: '0.1'\n", ["train.lr", "valid number", "'0.1'"]),
        ("train:\n  lr: .inf\n", ["train.lr", "finite number"]),
        ("train:\n  seeds: [1, 1, 2]\n", ["train.seeds", "more than once: 1;"]),
        ("train:\n  seeds: [0, -3]\n", ["train.seeds", "seed -3"]),
        ("baseline:\n  trials: 3.0\n", ["baseline.trials", "valid integer"]),
    ],
)
def test_bad_params_yaml_is_a_usage_error(yaml_text, needles, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("params.yaml").write_text(yaml_text)
    assert_usage_error(run("train", "--gamma", "1.0", "--max-episodes", "1"), "params.yaml", *needles)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


def test_baseline_command_prints_summary_and_writes_files(tmp_path):
    r = run("baseline", "--controller", "lqr", "--trials", "3", "--out", str(tmp_path / "b"))
    assert r.exit_code == 0
    assert r.stdout.startswith("lqr: 200.0 ± 0.0 over 3 trials")
    assert r.stdout.strip().endswith(f"; wrote {tmp_path / 'b'}")  # every command names what it wrote
    assert json.loads((tmp_path / "b" / "metrics.json").read_text())["trials"] == 3


def test_train_then_evaluate_commands(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = run("train", "--gamma", "0.99", "--seeds", "0,2", "--max-episodes", "5", "--stop", "none")
    assert r.exit_code == 0, r.output
    out = tmp_path / "data/train/gamma-0.99"
    assert sorted(p.name for p in out.iterdir()) == ["curves.csv", "seed-0", "seed-2", "summary.json", "timing.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["params"]["max_episodes"] == 5 and summary["params"]["stop"] == "none"
    r = run("evaluate", "--gamma", "0.99", "--trials", "2", "--mode", "greedy")
    assert r.exit_code == 0, r.output
    ev = json.loads((tmp_path / "data/eval/gamma-0.99.json").read_text())
    assert list(ev["modes"]) == ["greedy"] and sorted(ev["modes"]["greedy"]["per_seed"]) == ["0", "2"]
    r = run("evaluate", "--policy", str(out / "seed-2/policy.pt"), "--trials", "2")
    assert r.exit_code == 0 and "[sample]" in r.stdout and "[greedy]" in r.stdout


def test_malformed_policy_file_names_the_path(tmp_path):
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"not a torch file")
    assert_usage_error(run("evaluate", "--policy", str(bad)), str(bad), "not a readable")


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    "args, needles",
    [
        (["train", "--gamma", "1", "--out", "taken"], ["--out taken", "existing file"]),
        (["baseline", "--controller", "lqr", "--out", "taken"], ["--out taken", "existing file"]),
        (["evaluate", "--gamma", "1.0", "--train-dir", "tdir", "--out", "tdir"], ["--out tdir", "existing directory"]),
        (["evaluate", "--policy", "taken", "--out", "tdir"], ["--out tdir", "existing directory"]),
        (["figures", "--out-dir", "taken"], ["--out-dir taken", "existing file"]),
        (["report", "--paper-dir", "taken"], ["--paper-dir taken", "existing file"]),
        (["train", "--gamma", "1", "--out", "/proc/cpreplicate-test/run"], ["/proc", "cannot create files"]),
        (["baseline", "--controller", "lqr", "--out", "n" * 250], ["--out", "250 bytes", "at most"]),
        (["train", "--gamma", "1", "--params", "tdir"], ["--params tdir", "not a file"]),
        (["train", "--gamma", "1", "--params", "latin1.yaml"], ["latin1.yaml", "not UTF-8"]),
    ],
)
def test_output_and_params_problems_are_found_before_any_work(args, needles, tmp_path, monkeypatch):
    """Item 10/11: one line, exit 2, nothing written or changed."""
    monkeypatch.chdir(tmp_path)
    Path("taken").write_text("a file\n")
    Path("tdir").mkdir()
    Path("latin1.yaml").write_bytes("train:\n  lr: 0.01 # \xe9\n".encode("latin-1"))
    before = _tree(tmp_path)
    assert_usage_error(run(*args), *needles)
    assert _tree(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["latin1.yaml", "taken", "tdir"]


def test_an_explicit_params_file_is_read_and_a_missing_default_means_defaults(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("mine.yaml").write_text("baseline:\n  trials: 2\n")
    r = run("baseline", "--controller", "lqr", "--params", "mine.yaml", "--out", "b")
    assert r.exit_code == 0, r.output
    assert json.loads(Path("b/metrics.json").read_text())["trials"] == 2
    r = run("baseline", "--controller", "lqr", "--trials", "1", "--out", "c")  # no params.yaml here: defaults
    assert r.exit_code == 0 and json.loads(Path("c/metrics.json").read_text())["seed"] == 0


def test_yaml_floats_without_a_dot_are_floats(tmp_path, monkeypatch):
    """`dvc exp run -S train.lr=1e-3` writes `lr: 1e-3`, a string to YAML 1.1 readers."""
    from cpreplicate.dataio.config import load_params

    Path(tmp_path / "p.yaml").write_text("train:\n  lr: 1e-3\n  gammas: [1e0, 0.5]\n")
    p = load_params(tmp_path / "p.yaml").train
    assert p.lr == 0.001 and p.gammas == [1.0, 0.5]


def test_baseline_without_controller_runs_every_listed_controller(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("params.yaml").write_text("baseline:\n  controllers: [lqr, paper]\n  trials: 2\n")
    r = run("baseline")
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0].startswith("lqr:") and r.stdout.splitlines()[1].startswith("paper:")
    assert sorted(p.name for p in Path("data/baseline").iterdir()) == ["lqr", "paper"]


@pytest.mark.parametrize("umask, file_mode, dir_mode", [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700)])
def test_outputs_honour_the_umask(umask, file_mode, dir_mode, tmp_path):
    """Item 16: results are for reading; tempfile's 0600 must not leak into them."""
    import os

    old = os.umask(umask)
    try:
        assert run("baseline", "--controller", "lqr", "--trials", "1", "--out", str(tmp_path / "b")).exit_code == 0
    finally:
        os.umask(old)
    assert (tmp_path / "b").stat().st_mode & 0o777 == dir_mode
    for name in ("metrics.json", "returns.csv"):
        assert (tmp_path / "b" / name).stat().st_mode & 0o777 == file_mode


def test_an_oserror_mid_run_is_one_line_naming_the_path(tmp_path, monkeypatch):
    """Item 10: a full disk is reported, not a traceback."""
    import errno

    from cpreplicate.stages import baseline

    def full(path, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(baseline, "write_csv_atomic", full)
    r = run("baseline", "--controller", "lqr", "--trials", "1", "--out", str(tmp_path / "b"))
    assert r.exit_code == 1
    [line] = r.stderr.strip().splitlines()
    assert line.startswith(f"Error: {tmp_path}/") and line.endswith("returns.csv: No space left on device")
    assert list(tmp_path.iterdir()) == []  # the staging directory went with the failure


def test_help_lists_every_train_choice():
    """Item 23: the options come from TrainParams, so none is missing from --help."""
    from cpreplicate.dataio.config import TrainParams

    out = " ".join(run("train", "--help").output.split())
    for name, field in TrainParams.model_fields.items():
        if name in ("gammas", "seeds"):
            continue
        assert "--" + name.replace("_", "-")[:12] in out, name
    for choice in ("adam", "sgd", "gym", "ema", "none", "torch", "numpy", "float32"):
        assert choice in out


@pytest.mark.parametrize("text", [
    "train:\n  seeds: [010, 3]\n  lr: 1e-3\n",
    "train:\n  gammas: [1.0, 0.5]\n  max_episodes: 0o12\n",
    "evaluate:\n  trials: 0x10\n",
])
def test_params_are_read_as_dvc_reads_them(text, tmp_path):
    """YAML 1.2 through ruamel's safe loader, as `dvc params diff` and `dvc exp run -S`
    see the file: `010` is 10 (8 in YAML 1.1)."""
    from dvc.utils.serialize import parse_yaml

    from cpreplicate.dataio.config import Params, load_params

    (tmp_path / "p.yaml").write_text(text)
    assert load_params(tmp_path / "p.yaml") == Params.model_validate(parse_yaml(text, "p.yaml"))


@pytest.mark.parametrize(
    "text, needles",
    [
        ("train:\n  lr: 1:30\n", ["train.lr", "valid number", "'1:30'"]),  # YAML 1.1: 90.0
        ("train:\n  normalize_returns: off\n", ["train.normalize_returns", "valid boolean", "'off'"]),  # 1.1: False
        ("train:\n  lr: 0.1\n  lr: 0.2\n", ["duplicate key", "lr"]),
        ("train:\n  lr: 0.1\ntrain:\n  lr: 0.2\n", ["duplicate key", "train"]),
        ("a: &a [x, x]\nb: &b [*a, *a]\nc: [*b, *b]\n", ["alias", "line 2"]),
        ("train: " + "[" * 20_000 + "]" * 20_000 + "\n", ["nested deeper than"]),
        ("train:\n  seeds: [" + "{" * 30 + "}" * 30 + "]\n", ["nested deeper than"]),
        ("train:\n  max_episodes: " + "9" * 5_000 + "\n", ["5000 characters", "at most"]),
        ("train:\n  seeds: [" + ", ".join(map(str, range(20_000))) + "]\n", ["train.seeds", "at most 10000 seeds"]),
    ],
)
@pytest.mark.slow
def test_params_bounds_and_yaml_1_2_are_one_short_line(text, needles, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("params.yaml").write_text(text)
    r = run("train", "--gamma", "1.0", "--max-episodes", "1")
    assert_usage_error(r, "params.yaml", *needles)
    assert len(r.output) < 400  # the input is quoted to about 200 characters at most
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


def test_params_billion_laughs_is_refused_at_once(tmp_path):
    from cpreplicate.dataio.config import load_params

    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")]
    (tmp_path / "p.yaml").write_text("\n".join(lines) + "\n")
    with pytest.raises(BadInput, match="alias") as exc:
        load_params(tmp_path / "p.yaml")
    assert len(str(exc.value)) < 200


@pytest.mark.parametrize(
    "args, needles",
    [
        (["train", "--gamma", "1", "--seeds", "0-99999999999999999999999"], ["--seeds", "above 4294967295"]),
        (["train", "--gamma", "1", "--seeds", "9" * 5_000], ["--seeds", "above 4294967295"]),
        (["train", "--gamma", "1", "--seeds", "4294967290-4294967296"], ["--seeds", "above 4294967295"]),
        (["train", "--gamma", "1", "--seed", "99999999999999999999"], ["--seed", "at most 4294967295"]),
        (["train", "--gamma", "1", "--threads", "100000"], ["--threads", "less than or equal to 256"]),
        (["train", "--gamma", "1", "--workers", "100000"], ["--workers", "less than or equal to 256"]),
        (["train", "--gamma", "1", "--checkpoint-every", "9" * 30], ["--checkpoint-every", "less than or equal to"]),
        (["evaluate", "--gamma", "1.0", "--trials", "10000000000"], ["--trials", "less than or equal to 10000"]),
        (["evaluate", "--gamma", "1.0", "--seed", "9" * 40], ["--seed", "less than or equal to"]),
        (["evaluate", "--policy", "p.pt", "--trials", "1e10"], ["--trials", "not an integer"]),
        (["baseline", "--controller", "lqr", "--trials", "100000000"], ["--trials", "less than or equal to 10000"]),
        (["gradcheck", "--seed", "100000000000000000000000"], ["seed", "at most 4294967295"]),
        (["gradcheck", "--seed", "1e23"], ["--seed", "not an integer"]),
        (["gradcheck", "--episodes", "10000000"], ["episodes", "at most 1000"]),
        (["leader", "--workers", "100000"], ["--workers", "less than or equal to 256"]),
    ],
)
def test_numbers_with_a_resource_meaning_are_bounded_before_any_work(args, needles, tmp_path, monkeypatch):
    """Issue 19: an OverflowError, an ArrayMemoryError or a segfault (--threads 100000)
    before; now one line, exit 2, nothing written."""
    monkeypatch.chdir(tmp_path)
    assert_usage_error(run(*args), *needles)
    assert list(tmp_path.iterdir()) == []


def test_evaluation_size_is_bounded_by_trials_times_seeds(tmp_path):
    from cpreplicate.stages.evaluate import MAX_RETURNS, _validate

    assert _validate(10_000, "both", 0, MAX_RETURNS // 10_000) == ["sample", "greedy"]
    with pytest.raises(BadInput, match="episodes per mode"):
        _validate(10_000, "both", 0, MAX_RETURNS // 10_000 + 1)
