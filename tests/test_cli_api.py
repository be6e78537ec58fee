"""Issue 22: the Python API a notebook uses (cpreplicate/__init__.py), and its example."""

from __future__ import annotations

import doctest
import subprocess
import sys

import cpreplicate


def test_the_docstring_example_runs(tmp_path, monkeypatch):
    """Trains two seeds, evaluates them, plays a policy in gymnasium's CartPole-v0."""
    monkeypatch.chdir(tmp_path)
    result = doctest.testmod(cpreplicate, optionflags=doctest.ELLIPSIS, verbose=False)
    assert result.attempted >= 10 and result.failed == 0
    assert (tmp_path / "run" / "summary.json").is_file()


def test_every_exported_name_resolves_to_the_function_it_names():
    from cpreplicate.stages import evaluate as evaluate_module
    from cpreplicate.engine import reinforce

    for name in cpreplicate.__all__:
        assert getattr(cpreplicate, name) is not None, name
    assert cpreplicate.train is reinforce.train
    assert cpreplicate.evaluate_run is evaluate_module.evaluate_run
    assert set(cpreplicate.__all__) <= set(dir(cpreplicate))


def test_import_cpreplicate_stays_light():
    code = "import sys, cpreplicate; assert 'torch' not in sys.modules and 'matplotlib' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
