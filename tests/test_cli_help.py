"""Issue 22: `--help` keeps its defaults and reads at 80 columns; flags take no value."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cpreplicate.cli import app
from cpreplicate.options import LONG_HELP, SHORT_HELP
from cpreplicate.dataio.config import TrainParams

from conftest import REPO

runner = CliRunner()
COMMANDS = ("baseline", "train", "evaluate", "leader", "sensitivity", "figures", "report", "gradcheck", "verify")
CLI = str(Path(sys.executable).parent / "cpreplicate")


def help_of(*args: str, cwd: Path | None = None) -> str:
    r = runner.invoke(app, [*args, "--help"], env={"COLUMNS": "80"}) if cwd is None else None
    if r is None:
        p = subprocess.run([CLI, *args, "--help"], capture_output=True, text=True, cwd=cwd,
                           env={**os.environ, "COLUMNS": "80"}, timeout=60)
        assert p.returncode == 0, p.stderr
        return p.stdout
    assert r.exit_code == 0, r.output
    return r.output


def records(text: str) -> dict[str, str]:
    """Option -> its help text (joined over its lines), from click's plain help layout."""
    out: dict[str, str] = {}
    current = None
    for line in text.split("Options:", 1)[1].splitlines():
        m = re.match(r"  (-\S.*?)(?:\s{2,}(.*))?$", line)
        if m and not line.startswith("   "):
            current = m.group(1).split()[0].rstrip(",")
            if current == "-h":
                current = "--help"
            out[current] = m.group(2) or ""
        elif current is not None and line.strip():
            out[current] += " " + line.strip()
    return out


@pytest.mark.parametrize("command", COMMANDS)
def test_help_fits_80_columns_and_names_are_whole(command):
    text = help_of(command)
    assert max(len(line) for line in text.splitlines()) <= 80
    assert "…" not in text
    assert "<bool>" not in text  # a flag takes no value


def test_every_train_option_shows_its_default_in_full():
    text = help_of("train")
    recs = records(text)
    for name in TrainParams.model_fields:
        if name in ("gammas", "seeds"):
            continue
        flag = "--" + name.replace("_", "-")
        [key] = [k for k in recs if k == flag]  # the whole name, never cut
        assert "[default: " in recs[key], (flag, recs[key])
    assert "[default: data/train/gamma-G]" in recs["--out"]
    assert "[default: train.seeds" in recs["--seeds"]
    assert "[default: ./params.yaml" in recs["--params"]
    assert "[default: resume]" in recs["--resume"]


def test_params_options_show_the_params_files_value(tmp_path):
    """The default shown is the value the params file gives (the repository's by default)."""
    recs = records(help_of("train", cwd=REPO))
    assert "[default: 0.01 (from params.yaml)]" in recs["--lr"]
    assert "[default: normalize-returns (from params.yaml)]" in recs["--normalize-returns"]
    own = tmp_path / "p.yaml"
    own.write_text("train:\n  lr: 0.005\n  normalize_returns: false\n")
    recs = {k: "".join(v.split()) for k, v in records(help_of("train", "--params", str(own))).items()}  # a long path wraps
    assert f"[default:0.005(from{own})]" in recs["--lr"]
    assert f"[default:no-normalize-returns(from{own})]" in recs["--normalize-returns"]
    recs = records(help_of("train", cwd=tmp_path))  # no params.yaml: the built-in values
    assert "[default: 0.01]" in recs["--lr"] and "[default: unset]" in recs["--workers"]


def test_evaluate_train_dir_has_help_and_out_its_default():
    recs = records(help_of("evaluate"))
    assert "summary.json" in recs["--train-dir"] and "[default: data/train/gamma-G]" in recs["--train-dir"]
    assert "[default: data/eval/gamma-G.json" in recs["--out"]
    recs = records(help_of("figures"))
    assert "[default: paper/figures]" in recs["--out-dir"] and "[default: data]" in recs["--data-dir"]


def test_stop_help_is_short_at_80_columns():
    text = help_of("train")
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("  --stop "))
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("  -"))
    assert end - start <= 7, "\n".join(lines[start:end])


def test_every_long_description_has_a_short_help_and_a_docs_entry():
    """A params field whose description fills a screen gets a short --help text; the whole
    description is in docs/cli.md."""
    from cpreplicate.dataio import config

    docs = " ".join((REPO / "docs" / "cli.md").read_text().split())
    for block, name in SHORT_HELP:
        model = type(getattr(config.Params(), block))
        full = " ".join(model.model_fields[name].description.split())
        assert full in docs, (block, name)
    for block in ("train", "leader", "evaluate", "baseline", "figures", "sensitivity"):
        model = type(getattr(config.Params(), block))
        for name, field in model.model_fields.items():
            if len(" ".join((field.description or "").split())) > LONG_HELP:
                assert (block, name) in SHORT_HELP or name in ("sweep",), (block, name)


def test_dash_h_is_help():
    for command in ((), ("train",), ("evaluate",)):
        a = runner.invoke(app, [*command, "-h"], env={"COLUMNS": "80"})
        b = runner.invoke(app, [*command, "--help"], env={"COLUMNS": "80"})
        assert a.exit_code == b.exit_code == 0 and a.output == b.output


def test_a_flag_takes_no_value():
    r = runner.invoke(app, ["train", "--gamma", "1", "--fresh", "true"])
    assert r.exit_code == 2 and "true" in r.stderr
    assert "--fresh " in help_of("train") and "--fresh <" not in help_of("train")


def test_typer_completion_is_on():
    """`--install-completion` and `--show-completion` are in the top-level help, and the
    completion hook answers (click's bash protocol, as the installed script calls it)."""
    recs = records(help_of())
    assert "--install-completion" in recs and "--show-completion" in recs
    p = subprocess.run([CLI], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "_CPREPLICATE_COMPLETE": "complete_bash",
                            "COMP_WORDS": "cpreplicate figures --allow", "COMP_CWORD": "2"})
    assert p.returncode == 0 and p.stdout.split() == ["--allow-partial"], (p.stdout, p.stderr)
