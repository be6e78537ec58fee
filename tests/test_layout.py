"""The package's layout is its architecture: layers as packages, imports only downwards.

Every import of a cpreplicate module is read from the source with `ast`, at module level
and inside functions (the CLI and the stages import lazily to keep start-up fast) and
under `if TYPE_CHECKING:` alike, so a lazy import cannot hide a circle or a reach upwards.

The layers, lowest first (a module may import its own layer and the layers below):

  0  cpreplicate.errors, cpreplicate.signals: process-wide plumbing that imports nothing
     of the package
  1  cpreplicate.dataio (params, the file formats, atomic files, torch.save's format, the
     readers of the data tree) and cpreplicate.task (CartPole's constants and physics, the
     physics controllers, gymnasium episodes): one layer, because the data contract states
     the task's constants (an episode is at most MAX_STEPS long) and the task's
     controllers are named by the params' vocabulary; the no-circle rule holds inside it
  2  cpreplicate.engine: the learner (policy, streams, batch, update, stops, checkpoints,
     shards, outputs, the run), its compiled kernels, the executors, evaluation trials
  3  cpreplicate.analysis: statistics and the claims' verdicts, pure functions of data
  4  cpreplicate.stages: one module per pipeline stage; a stage never imports another
  5  the commands: cpreplicate.cli (one function per command), cpreplicate.options (what
     the commands share: options from the params schema, parsing, one-line errors),
     cpreplicate.verify (`cpreplicate verify` trains and evaluates a slice: it composes
     the train command's engine and the evaluate stage, so it sits above the stages) and
     cpreplicate.__main__

cpreplicate/__init__.py imports nothing at import time (its API is resolved by name on
first use) and is outside the layers.
"""

from __future__ import annotations

import ast
from pathlib import Path

from conftest import REPO

PKG = REPO / "cpreplicate"
LAYERS = {
    "cpreplicate.errors": 0,
    "cpreplicate.signals": 0,
    "cpreplicate.dataio": 1,
    "cpreplicate.task": 1,
    "cpreplicate.engine": 2,
    "cpreplicate.analysis": 3,
    "cpreplicate.stages": 4,
    "cpreplicate.cli": 5,
    "cpreplicate.options": 5,
    "cpreplicate.verify": 5,
    "cpreplicate.__main__": 5,
}
MAX_LINES = 600
# Modules allowed over MAX_LINES, each with its reason. The other sessions' modules are
# split on their own branches (issue 20): until they merge, the analysis checks and the
# report keep their present size.
TOO_LONG_OK: dict[str, str] = {}  # path -> why it may be longer (none today)


def _name(path: Path) -> str:
    return ".".join(("cpreplicate", *path.relative_to(PKG).with_suffix("").parts)).removesuffix(".__init__")


MODULES = {_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _resolve(node: ast.ImportFrom, alias: ast.alias) -> str:
    """The module `from X import alias` names: X.alias if that is a module, else X."""
    assert node.module is not None
    sub = f"{node.module}.{alias.name}"
    return sub if sub in MODULES else node.module


def imports_of(path: Path) -> set[str]:
    """cpreplicate modules `path` imports anywhere (functions, TYPE_CHECKING blocks too)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "cpreplicate"}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "cpreplicate":
            assert node.level == 0, f"{path}: relative import"
            found |= {_resolve(node, a) for a in node.names}
    return found - {_name(path), "cpreplicate"}


GRAPH = {name: imports_of(path) for name, path in MODULES.items()}


def layer(module: str) -> int | None:
    for prefix, level in LAYERS.items():
        if module == prefix or module.startswith(prefix + "."):
            return level
    return None


def test_every_module_has_a_layer():
    assert sorted(m for m in MODULES if layer(m) is None) == ["cpreplicate"]


def test_every_imported_module_exists():
    missing = {m: sorted(GRAPH[m] - set(MODULES)) for m in GRAPH if GRAPH[m] - set(MODULES)}
    assert missing == {}


def test_no_import_circle_lazy_imports_included():
    """Depth-first search over the whole graph: a back edge is a circle."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    circles: list[list[str]] = []

    def visit(mod: str, path: list[str]) -> None:
        state[mod] = 1
        for dep in sorted(GRAPH.get(mod, ())):
            if state.get(dep) == 1:
                circles.append(path[path.index(dep):] + [dep])
            elif dep not in state:
                visit(dep, [*path, dep])
        state[mod] = 2

    for mod in sorted(GRAPH):
        if mod not in state:
            visit(mod, [mod])
    assert circles == []


def stage_of(module: str) -> str | None:
    """The stage a module belongs to: cpreplicate.stages.figures.panels is the figures stage's."""
    parts = module.split(".")
    return ".".join(parts[:3]) if parts[:2] == ["cpreplicate", "stages"] and len(parts) > 2 else None


def test_no_stage_imports_another_stage():
    """What two stages share lives a layer down (episodes, policy, trials, stats), so
    editing one stage leaves another stage's outputs current. A stage that is a package
    (figures) imports its own modules."""
    stages = {stage_of(m) for m in MODULES} - {None}
    assert {"cpreplicate.stages.baseline", "cpreplicate.stages.evaluate", "cpreplicate.stages.report"} <= stages
    borrowed = {m: sorted(d for d in GRAPH[m] if stage_of(d) not in (None, stage_of(m)))
                for m in sorted(MODULES) if stage_of(m)}
    assert {m: d for m, d in borrowed.items() if d} == {}


def test_each_layer_imports_only_its_own_and_lower_layers():
    upwards = {m: sorted(d for d in GRAPH[m] if (layer(d) or 0) > (layer(m) or 0)) for m in GRAPH if m != "cpreplicate"}
    assert {m: d for m, d in upwards.items() if d} == {}


def test_the_package_init_imports_nothing_at_import_time():
    tree = ast.parse((PKG / "__init__.py").read_text())
    top = [n for n in tree.body if isinstance(n, ast.Import) or (isinstance(n, ast.ImportFrom) and n.module != "__future__")]
    assert top == []


def test_no_module_is_over_600_lines():
    lengths = {str(p.relative_to(REPO)): len(p.read_text().splitlines()) for p in MODULES.values()}
    over = {p: n for p, n in lengths.items() if n > MAX_LINES and p not in TOO_LONG_OK}
    assert over == {}
    # an exception that no longer needs to be one is dropped from the list
    assert {p for p in TOO_LONG_OK if lengths.get(p, 0) <= MAX_LINES} == set()


def test_the_package_holds_no_leftover_of_a_merge_or_an_editor():
    # a conflicted merge once left formats/sensitivity.py.orig in the package tree, where
    # it was committed, never imported, and read by no one
    leftovers = [p for p in PKG.rglob("*") if p.is_file() and (p.suffix in {".orig", ".rej", ".bak", ".swp"}
                                                               or p.name.endswith("~"))]
    assert leftovers == []
