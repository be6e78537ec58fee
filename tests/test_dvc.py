"""dvc.yaml against the code: every stage depends on every module its command imports.

A module missing from a stage's deps means an edit there leaves that stage's committed
outputs stale while `dvc repro` says everything is up to date. The import closure is
computed from the source (every `import` of a cpreplicate module anywhere in a module,
including function-level ones, which the CLI uses to keep --help fast), starting from the
CLI command the stage runs, so it can only over-approximate what runs.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "cpreplicate"


def _is_module(module: str) -> bool:
    rel = module.split(".", 1)[1].replace(".", "/") if "." in module else ""
    return (PKG / f"{rel}.py").is_file() or (PKG / rel / "__init__.py").is_file()


def _with_packages(modules: set[str]) -> set[str]:
    """Importing cpreplicate.a.b runs cpreplicate/a/__init__.py too."""
    out = set(modules)
    for m in modules:
        parts = m.split(".")
        out |= {".".join(parts[:i]) for i in range(2, len(parts))}
    return out


def _imports(tree: ast.AST) -> set[str]:
    """cpreplicate modules imported anywhere in `tree` (with the packages they are in)."""
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("cpreplicate.")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "cpreplicate":
            # from cpreplicate import physics / from cpreplicate.analysis import claims: modules by name
            found |= {f"{node.module}.{a.name}" for a in node.names if _is_module(f"{node.module}.{a.name}")}
            if node.module != "cpreplicate":
                found.add(node.module)  # a module, or a package whose __init__ runs
    return _with_packages(found)


def _path(module: str) -> str:
    rel = module.split(".", 1)[1].replace(".", "/")
    return f"cpreplicate/{rel}.py" if (PKG / f"{rel}.py").is_file() else f"cpreplicate/{rel}/__init__.py"


ENTRY = {"cpreplicate.cli", "cpreplicate.__main__"}  # the console script: walked per command, below


def closure(start: set[str]) -> set[str]:
    seen: set[str] = set(ENTRY)
    todo = list(start)
    while todo:
        mod = todo.pop()
        if mod in seen:
            continue
        seen.add(mod)
        todo += _imports(ast.parse((ROOT / _path(mod)).read_text()))
    return seen


def command_closure(command: str) -> set[str]:
    """Modules `cpreplicate COMMAND` may run: the console script (__main__.py, cli.py),
    cli.py's module-level imports, those inside the command's function and the helpers it
    calls, and everything they import."""
    tree = ast.parse((PKG / "cli.py").read_text())
    top = _imports(ast.Module(body=[n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))], type_ignores=[]))
    helpers = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    fn = helpers[command]
    start = top | _imports(fn)
    # module-level helpers the command calls (resolve_params, ...) and their imports
    called = {n.func.id for n in ast.walk(fn) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    for name in called & set(helpers):
        start |= _imports(helpers[name])
    # cli.py's function-level imports for other commands are not this command's, so
    # closure() starts from the parts of cli.py this command uses, never from cli.py whole
    return closure(start - ENTRY)


def _stages() -> dict[str, dict]:
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    return {name: st.get("do", st) for name, st in stages.items()}


def _commands(stage: dict) -> set[str]:
    cmds = stage["cmd"] if isinstance(stage["cmd"], list) else [stage["cmd"]]
    return {re.match(r"cpreplicate (\w+)", c).group(1) for c in cmds}


@pytest.mark.parametrize("name", sorted(_stages()))
def test_stage_deps_list_exactly_the_modules_its_command_imports(name):
    stage = _stages()[name]
    need = set().union(*(command_closure(c) for c in _commands(stage)))
    need_paths = {_path(m) for m in need} - {"cpreplicate/__init__.py"}
    deps = {d for d in stage.get("deps", []) if isinstance(d, str) and d.startswith("cpreplicate/")}
    listed = {d for d in deps if d.endswith(".py")}
    # package data a stage reads (the report's fingerprints.json) is listed too, and exists
    assert all((ROOT / d).is_file() for d in deps - listed), sorted(deps - listed)
    assert not need_paths - listed, f"stage {name}: dvc.yaml deps miss {sorted(need_paths - listed)}"
    assert not listed - need_paths, f"stage {name}: dvc.yaml deps list modules it never imports: {sorted(listed - need_paths)}"


def test_every_params_key_a_stage_reads_exists_and_checkpoints_are_dvcignored():
    from cpreplicate.dataio.config import Params

    fields = {b: set(m.model_fields) for b, m in ((b, type(getattr(Params(), b))) for b in Params.model_fields)}
    for name, stage in _stages().items():
        for key in stage.get("params", []):
            block, _, field = str(key).partition(".")
            assert block in fields and (not field or field in fields[block]), (name, key)
    ignored = (ROOT / ".dvcignore").read_text()
    assert "data/train/.*.ckpt" in ignored and "data/train/.*.tmp" in ignored


def test_closure_finds_function_level_imports():
    """The check itself: evaluate's command imports evaluate.py inside its function, and
    evaluate.py needs policy.py (logit_gap): both must be found. The evaluation borrows
    nothing from a sibling stage or the training engine: editing them leaves it current."""
    got = command_closure("evaluate")
    assert {"cpreplicate.stages.evaluate", "cpreplicate.engine.policy", "cpreplicate.dataio.config"} <= got
    assert not got & {"cpreplicate.engine.reinforce", "cpreplicate.engine.executors", "cpreplicate.stages.baseline"}
    assert "cpreplicate.stages.figures" not in command_closure("baseline")


def _outputs() -> list[tuple[str, dict]]:
    """(path, options) of every stage's outs, metrics and plots, foreach items expanded."""
    found = []
    for name, stage in _stages().items():
        for section in ("outs", "metrics", "plots"):
            for entry in stage.get(section, []):
                path, opts = (next(iter(entry.items())) if isinstance(entry, dict) else (entry, {}))
                found.append((str(path), opts or {}))
    return found


def test_every_output_travels_with_the_clone():
    """No output lives only in a local DVC cache: a fresh clone (there is no remote) has
    every result, `dvc status` is clean there, and a variant reruns only what it touches."""
    kept = [path for path, opts in _outputs() if opts.get("cache", True)]
    assert not kept, f"outputs left to the DVC cache (add cache: false): {kept}"


def _git_files(pattern: str) -> list[str]:
    import subprocess

    out = subprocess.run(["git", "ls-files", "--", pattern], cwd=ROOT, capture_output=True, text=True)
    if out.returncode:
        pytest.skip("not a git checkout")
    return out.stdout.split()


def test_wall_times_are_outside_every_hash():
    """timing.json and wall.csv differ between byte-identical runs: DVC must not hash them,
    or a rerun that reproduces every result would look changed downstream."""
    import subprocess
    import shutil

    walls = [p for p in _git_files("data") if Path(p).name in ("timing.json", "wall.csv")]
    assert len(walls) >= 8, walls  # one per train run at least: the committed pipeline's
    dvc = shutil.which("dvc")
    if dvc is None:
        pytest.skip("dvc not installed")
    out = subprocess.run([dvc, "check-ignore", "--stdin"], cwd=ROOT, input="\n".join(walls), capture_output=True, text=True)
    assert sorted(out.stdout.split()) == sorted(walls)
    results = [p for p in _git_files("data") if Path(p).name in ("curves.csv", "summary.json", "policy.pt")][:50]
    out = subprocess.run([dvc, "check-ignore", "--stdin"], cwd=ROOT, input="\n".join(results), capture_output=True, text=True)
    assert out.stdout.split() == []  # results are hashed


@pytest.mark.slow
def test_the_committed_pipeline_is_up_to_date():
    """`dvc status` of the checkout: every committed output is what dvc.lock says, and no
    stage is stale against the code and params (a fresh clone in CI is exactly that)."""
    import json
    import shutil
    import subprocess

    dvc = shutil.which("dvc")
    if dvc is None or not _git_files("dvc.lock"):
        pytest.skip("dvc not installed or not a git checkout")
    out = subprocess.run([dvc, "status", "--json"], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == {}, out.stdout[:2000]


def test_the_committed_report_was_made_from_committed_code():
    """The report states the code it came from: a committed report must not carry the
    warning a run from a tree with uncommitted code changes writes (provenance.dirty)."""
    for name in ("report.md", "report.tex"):
        text = (ROOT / "paper" / name).read_text(encoding="utf-8")
        assert "the working tree has uncommitted changes" not in text, name
        assert "no uncommitted changes there" in text, name


def test_top_level_plots_overlay_every_gamma_and_open_offline():
    """dvc.yaml's plots overlay the gammas params.yaml trains (a gamma added there must be
    added here), and the HTML template .dvc/config names carries Vega itself: no script
    from a CDN, so `dvc plots show` opens without a network."""
    import configparser

    doc = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    gammas = yaml.safe_load((ROOT / "params.yaml").read_text())["train"]["gammas"]
    names = [f"gamma-{float(g)!r}" for g in gammas]
    plots = {k: v for p in doc["plots"] for k, v in p.items()}
    assert list(plots["learning-curves"]["y"]) == [f"data/plots/{n}.csv" for n in names]
    assert plots["solved-by-episode"]["y"] == {"data/plots/solved.csv": names}
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / ".dvc" / "config")
    page = (ROOT / ".dvc" / cfg["plots"]["html_template"]).read_text()
    assert "{plot_divs}" in page and "{scripts}" not in page  # DVC's CDN <script> tags go into {scripts}
    assert not re.search(r"<script[^>]+src=", page)
    assert page.count("<script>") == 3 and "vegaEmbed" in page


def test_metrics_show_is_a_small_table():
    """`dvc metrics show` of the committed metrics is a small table: no per-seed fields. Its
    columns are three numbers per gamma and a count per verdict word that occurs: with all
    five words present, 133 characters wide."""
    import shutil
    import subprocess

    dvc = shutil.which("dvc")
    if dvc is None or not _git_files("paper/metrics"):
        pytest.skip("dvc not installed, or no committed metrics")
    out = subprocess.run([dvc, "metrics", "show"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    lines = out.splitlines()
    assert len(lines) >= 9 and max(map(len, lines)) <= 140, out  # a row per gamma and the tally
