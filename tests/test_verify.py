"""`cpreplicate verify`: the committed fingerprints are this arithmetic's, and a mismatch
names the output that differs and what it means for `dvc repro`."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from cpreplicate import verify as V
from cpreplicate.cli import app


def test_this_machine_reproduces_the_committed_fingerprints(monkeypatch, tmp_path):
    ok, lines = V.verify()
    assert ok, lines
    assert "reproduces the committed arithmetic" in lines[0]
    # a fingerprint that does not match is named, with what it means
    want = json.loads(V.FINGERPRINTS.read_text())
    fake = tmp_path / "fingerprints.json"
    fake.write_text(json.dumps({**want, "curves.csv": "0" * 64}))
    monkeypatch.setattr(V, "FINGERPRINTS", fake)
    result = CliRunner().invoke(app, ["verify"])
    assert result.exit_code == 1
    assert "does NOT reproduce" in result.output and "curves.csv differs" in result.output
    assert "dvc repro" in result.output and "eval.json differs" not in result.output


def test_fingerprints_ignore_package_versions_but_not_results(tmp_path):
    from cpreplicate.dataio.config import TrainParams
    from cpreplicate.engine.reinforce import train

    train(1.0, [0], TrainParams(max_episodes=5, stop="none", workers=1), tmp_path / "run")
    before = V.fingerprint_run(tmp_path / "run")
    summary = tmp_path / "run/summary.json"
    data = json.loads(summary.read_text())
    data["versions"]["numpy"] = "0.0"
    summary.write_text(json.dumps(data))
    assert V.fingerprint_run(tmp_path / "run") == before
    data["seeds"]["0"]["env_steps"] += 1
    summary.write_text(json.dumps(data))
    assert V.fingerprint_run(tmp_path / "run")["summary.json"] != before["summary.json"]
