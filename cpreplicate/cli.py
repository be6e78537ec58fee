"""The `cpreplicate` command line: one command per pipeline stage.

Each command only parses options, calls a plain function (which tests call directly) and
prints. Bad input raises `BadInput` in those functions before anything is written; here
it becomes one line on stderr and exit code 2. Heavy imports (torch, matplotlib) happen
inside the commands so that `--help` stays fast.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import re
import sys
import time
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Optional

import typer
from typer.core import TyperCommand, TyperGroup, TyperOption

from cpreplicate import __version__
from cpreplicate.config import (
    MAX_SEED,
    MAX_SEEDS,
    BaselineParams,
    EvaluateParams,
    FiguresParams,
    LeaderParams,
    SensitivityParams,
    TrainParams,
    check_gamma,
    ControllerName,
    check_seeds,
    gamma_dirname,
)
from cpreplicate.errors import BadInput

if TYPE_CHECKING:
    from pydantic import BaseModel

    from cpreplicate.signals import InterruptFlag


class _OneLineErrors(TyperGroup):
    """Usage errors (a mistyped option, a missing value, a non-number) as one line on
    stderr naming the problem, exit code 2, instead of a usage block in a rich box."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except typer.TyperException as exc:  # typer's click usage errors (BadParameter, NoSuchOption, ...)
            ctx = getattr(exc, "ctx", None)
            hint = f" ({ctx.command_path} --help lists the options)" if ctx is not None else ""
            message = " ".join(exc.format_message().split()).replace("Value error, ", "")
            typer.echo(f"Error: {message}{hint}", err=True)
            sys.exit(getattr(exc, "exit_code", 2))
        except typer.Abort:
            typer.echo("Aborted.", err=True)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


class _Command(TyperCommand):
    """A command whose params-generated options show, in --help, the default they take:
    the params file's value (--params, else ./params.yaml) or the built-in one. The file
    is read only for --help, and a file that cannot be read shows the built-in values."""

    def parse_args(self, ctx, args):
        ctx.meta["cpreplicate.args"] = list(args)  # --help is eager: --params is not parsed yet
        return super().parse_args(ctx, args)

    def format_help(self, ctx, formatter) -> None:
        blocks = getattr(self.callback, "__params_options__", None)
        if blocks is not None:
            block, fields = blocks
            values, source = _help_defaults(block, ctx.meta.get("cpreplicate.args", []))
            for param in self.params:
                if param.name in fields and isinstance(param, TyperOption):
                    shown = _default_text(param, values.get(param.name, fields[param.name].default), source)
                    param.help = f"{(param.help or '').split('  [default: ')[0]}  [default: {shown}]"  # once
        super().format_help(ctx, formatter)


def _help_defaults(block: str, args: list[str]) -> tuple[dict, str | None]:
    """`block`'s values in the params file the command line names (or ./params.yaml), and
    that file's name; the built-in values and None when there is none or it is unusable."""
    from cpreplicate.config import load_params, resolve_params_path

    given = None
    for i, arg in enumerate(args):
        if arg == "--params" and i + 1 < len(args):
            given = args[i + 1]
        elif arg.startswith("--params="):
            given = arg.split("=", 1)[1]
    try:
        path = resolve_params_path(given)
        if path is not None:
            return getattr(load_params(path), block).model_dump(), str(path)
    except (BadInput, OSError, ValueError):
        pass
    return {}, None


def _default_text(param, value, source: str | None) -> str:
    if value is None:
        text = "unset"
    elif isinstance(value, bool):
        text = (param.opts if value else param.secondary_opts)[0].lstrip("-")
    else:
        text = str(value)
    return f"{text} (from {source})" if source is not None else text


app = typer.Typer(
    cls=_OneLineErrors,
    add_completion=True,  # --install-completion and --show-completion
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    # plain click help: rich markup would swallow "[default: ...]" and, at 80 columns, cut
    # long option names in its table
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
    help="Replicate 'Using the REINFORCE Algorithm to Solve the Cartpole Problem', one stage per command.",
)


# Numbers on the command line are ASCII: Python's int() and float() also take '٣'
# (Arabic-Indic three), '²' fails inside them, and '1_000' passes; no one means those.
_INT = re.compile(r"[+-]?[0-9]+", re.ASCII)
_FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:inf|infinity|nan)", re.ASCII | re.I)


def ascii_int(text: str | int) -> int:
    if isinstance(text, int):  # a default, not typed by anyone
        return text
    if not _INT.fullmatch(text.strip()):
        raise typer.BadParameter(f"{text!r} is not an integer (ASCII digits only)")
    return int(text)


def ascii_float(text: str | float) -> float:
    if isinstance(text, (int, float)):
        return float(text)
    if not _FLOAT.fullmatch(text.strip()):
        raise typer.BadParameter(f"{text!r} is not a number (ASCII digits only)")
    return float(text)


PARAMS_OPTION = typer.Option(
    None, "--params", help="Params file to read defaults from.  [default: ./params.yaml if there is one, else built-in defaults]"
)


def fail(message: str, code: int = 2) -> None:
    typer.echo(f"Error: {message}", err=True)
    raise typer.Exit(code)


# What a command has kept when a signal ends it through the console script's handler
# (cpreplicate.__main__); train, leader and sensitivity turn signals into a checkpoint
# instead (`interruptible`), and say so themselves.
KEPT_ON_SIGNAL = {
    "baseline": "the controllers reported above are written; the interrupted one wrote nothing",
    "evaluate": "nothing was written (the output is written only when every policy is evaluated)",
    "figures": "the figure files written so far are complete, manifest.json is not updated; run it again",
    "report": "the report files written so far are complete; run it again",
}


def _signal_name(signum: int) -> str:
    import signal

    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def handles_bad_input(fn: Callable) -> Callable:
    """BadInput -> one line, exit 2 (nothing was written). An OSError during the work (disk
    full, a file system turned read-only) -> one line naming the path, exit 1. A signal's
    exit (SIGINT 130, SIGTERM 143) -> one line saying what was kept."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SystemExit as exc:
            signum = getattr(exc, "signum", None)
            if signum is not None:
                with contextlib.suppress(Exception):  # a closed stderr must not turn it into a traceback
                    kept = KEPT_ON_SIGNAL.get(fn.__name__, "nothing was written")
                    typer.echo(f"{fn.__name__} interrupted by {_signal_name(signum)}; {kept}", err=True)
            raise
        except BadInput as exc:
            fail(str(exc))
        except OSError as exc:
            where = exc.filename if exc.filename is not None else "output"
            fail(f"{where}: {exc.strerror or exc}", code=1)

    return wrapper


def _version(value: bool) -> None:
    if value:
        typer.echo(f"cpreplicate {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """Replicate the paper: baseline -> train -> evaluate -> figures -> report (`dvc repro` runs them all)."""


_SEED_PART = re.compile(r"([0-9]+)(?:-([0-9]+))?", re.ASCII)


def parse_seeds(spec: str) -> list[int]:
    """'0-9' -> 0..9, '0,3,7' -> [0, 3, 7], '0-2,5' -> [0, 1, 2, 5] (sorted). A seed may
    appear once (`config.check_seeds`, the rule params.yaml follows too)."""
    allowed = "a list like '0-9', '0,3,7' or '0-2,5' of integers >= 0, each once"
    ranges: list[range] = []
    for part in spec.split(","):
        m = _SEED_PART.fullmatch(part.strip())
        if not m:
            raise BadInput(f"--seeds {spec!r} is malformed; expected {allowed}")
        if any(len(g.lstrip("0")) > 2 * len(str(MAX_SEED)) for g in m.groups() if g is not None):
            raise BadInput(f"--seeds {spec!r} has a seed above {MAX_SEED}; expected {allowed}")  # before int() reads it
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        if b < a:
            raise BadInput(f"--seeds {spec!r} has a descending range {part.strip()!r}; expected {allowed}")
        ranges.append(range(a, b + 1))
    what = f"--seeds {spec!r}"
    count = sum(r.stop - r.start for r in ranges)  # not len(range): it overflows past 2**63
    if count > MAX_SEEDS:  # '0-10000000000' must not become a list first
        raise BadInput(f"{what}: {count} seeds given; at most {MAX_SEEDS} seeds per run (split the set over several runs)")
    if max(r.stop - 1 for r in ranges) > MAX_SEED:
        raise BadInput(f"--seeds {spec!r} has a seed above {MAX_SEED}; expected {allowed}")
    return check_seeds([s for r in ranges for s in r], what)


def _optional_base(ann):
    """`int | None` (Optional[int]) -> int; any other annotation as it is. On the command
    line an optional field is simply an option that was not given."""
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return ann


# Help for the params fields whose description would fill a screen at 80 columns; the
# whole description is in docs/cli.md (and in config.py, and at the key in params.yaml).
SHORT_HELP = {
    ("train", "gamma1_seeds"): "Seeds at gamma = 1: train.seeds plus the next unused integers, so a superset "
                               "of every other gamma's (n >= 39 for a 95% prediction interval).",
    ("train", "stop"): "When a learner stops: gym (100-episode mean >= 195, the paper's \"solved\"), ema, "
                       "ema-2017, perfect-100; none and all train on and save each rule's policy as it fires "
                       "(docs/cli.md).",
    ("train", "backend"): "Gradient and optimizer step: compiled (numba, the same bits on every CPU), torch "
                          "(autograd) or numpy (Algorithm 1's backprop); docs/cli.md.",
    ("train", "executor"): "Where the learners train: local worker processes or ray tasks (RAY_ADDRESS; the "
                           "cluster extra). Never changes a result.",
    ("train", "workers"): "Processes (local) or Ray tasks at most [unset: cores, or Ray CPUs, / threads]. "
                          "Never changes a result.",
    ("leader", "arithmetic"): "torch's CPU kernels: native (reproducible on CPUs of the same instruction "
                              "sets) or pinned (the same bytes on every x86-64 CPU, ~2x slower); docs/cli.md.",
}
LONG_HELP = 200  # characters of a description above which a field needs a SHORT_HELP


def _block_of(model: type) -> str:
    from cpreplicate.config import Params

    [block] = [n for n, f in Params.model_fields.items() if f.annotation is model]
    return block


def with_params_options(model: type[BaseModel], skip: tuple[str, ...] = ()) -> Callable:
    """Give a command one option per field of a params block (pydantic model): the type,
    the allowed values and the help text all come from the model, so `--help` lists every
    choice of params.yaml, and shows the value params.yaml gives as the default
    (`_Command`). The command receives the options that were given as `overrides: dict`
    (field name -> value)."""
    fields = {n: f for n, f in model.model_fields.items() if n not in skip}
    block = _block_of(model)

    def option(name: str, field) -> inspect.Parameter:
        flag = "--" + name.replace("_", "-")
        doc = SHORT_HELP.get((block, name)) or " ".join((field.description or "").split())
        ann = _optional_base(field.annotation)
        kw: dict[str, Any] = {}
        if typing.get_origin(ann) is typing.Literal:
            pass  # the metavar lists the choices
        elif ann is bool:
            flag = f"{flag}/--no-{flag[2:]}"
        elif ann is int:
            kw["parser"] = ascii_int
        elif ann is float:
            kw["parser"] = ascii_float
        elif ann is not str:
            raise TypeError(f"{model.__name__}.{name}: no command-line parser for {ann!r}")
        # the default is shown when --help is formatted (_Command.format_help)
        opt = typer.Option(None, flag, help=doc, show_default=False, **kw)
        return inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=opt, annotation=Optional[ann])

    def decorate(fn: Callable) -> Callable:
        sig = inspect.signature(fn)
        own = [p for p in sig.parameters.values() if p.name != "overrides"]

        @functools.wraps(fn)
        def wrapper(**kwargs):
            overrides = {n: kwargs.pop(n) for n in fields}
            return fn(**kwargs, overrides={k: v for k, v in overrides.items() if v is not None})

        marked = typing.cast(Any, wrapper)  # a function object takes attributes its type does not declare
        marked.__signature__ = sig.replace(parameters=own + [option(n, f) for n, f in fields.items()])
        marked.__params_options__ = (block, fields)  # copied onto the outer wrappers by functools.wraps
        return wrapper

    return decorate


def resolve_params(params_path: Path | None, block: str, overrides: dict):
    """The params: the params file's values (or the defaults), with the options given on
    the command line over `block`'s; a bad value names the option it came from, or the key."""
    from cpreplicate.config import load_params, validate_block

    params = load_params(params_path)
    values = getattr(params, block)
    new = validate_block(type(values), {**values.model_dump(), **overrides}, block, options=overrides)
    return params.model_copy(update={block: new})


# ---------------------------------------------------------------------------- baseline
@contextlib.contextmanager
def interruptible(command: str) -> Iterator["InterruptFlag"]:
    """SIGINT/SIGTERM as a flag for the block's work (installed before torch and numba
    load: a signal during their start-up must not land inside C++ code). The work saves
    what it can resume and raises signals.StageInterrupted: one line, the shell's exit
    code for the signal."""
    from cpreplicate.signals import InterruptFlag, StageInterrupted

    with InterruptFlag() as flag:
        try:
            yield flag
        except StageInterrupted as exc:
            typer.echo(f"{command}: {exc}. Run the same command again to resume.", err=True)
            raise typer.Exit(exc.exit_code) from None


@app.command(cls=_Command)
@handles_bad_input
@with_params_options(BaselineParams, skip=("controllers",))
def baseline(
    controller: Optional[ControllerName] = typer.Option(
        None, "--controller",
        help="The controller to run.  [default: every one of baseline.controllers]",
    ),
    out: Optional[Path] = typer.Option(None, "--out", help="Output directory, with --controller.  [default: data/baseline/CONTROLLER]"),
    params_path: Optional[Path] = PARAMS_OPTION,
    overrides: dict = {},
) -> None:
    """Run physics controllers on CartPole-v0 (the paper's Section 3.1 baseline and stronger ones)."""
    from cpreplicate.baseline import run_baseline, summary_line

    p = resolve_params(params_path, "baseline", overrides).baseline
    if controller is None and out is not None:
        raise BadInput("--out needs --controller: without it each controller writes data/baseline/NAME")
    for name in [controller] if controller is not None else p.controllers:
        where = out if out is not None else Path("data/baseline") / name
        typer.echo(f"{summary_line(run_baseline(name, trials=p.trials, seed=p.seed, out=out))}; wrote {where}")


# ------------------------------------------------------------------------------- train
class _Reporter:
    """Progress of a train run on stderr. On a terminal, a rich bar with the learners still
    training, the seeds solved, the mean EMA length and an ETA (an upper bound: learners
    stop when their rule fires). Without one, a plain line at every 5% of the episodes or
    after PLAIN_SECONDS, whichever comes first, never the same line twice (worker processes
    report the same episode more than once).

    `start_line` (what the run does before its first episode: compiling, starting workers)
    is printed once START_SECONDS have passed without an episode: a run whose checkpoint,
    lock or executor is refused ends before that with its one-line error alone (train's
    checks of those happen inside reinforce.train), and a run that starts at once needs no
    explanation."""

    PLAIN_SECONDS = 30.0
    START_SECONDS = 1.5

    def __init__(self, label: str, max_episodes: int, resuming: bool = False, start_line: str | None = None,
                 start_seconds: float | None = None) -> None:
        import threading

        self.label, self.max_episodes, self.resuming = label, max_episodes, resuming
        self.start_line, self.started = start_line, False
        self.lock = threading.Lock()
        self.timer = None
        if start_line is not None:
            self.timer = threading.Timer(self.START_SECONDS if start_seconds is None else start_seconds,
                                         self._say_start)
            self.timer.daemon = True
        self.tty = sys.stderr.isatty()
        self.every = max(1, max_episodes // 20)
        self.bar = None
        self.last_line = ""
        self.last_key: tuple | None = None
        self.last_time = time.monotonic()
        if self.tty:
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)

            self.bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(bar_width=20),
                MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=Console(stderr=True),  # progress is stderr's, results stdout's
                transient=False,
            )
            self.task = self.bar.add_task(label, total=max_episodes, info="")

    def __enter__(self) -> "_Reporter":
        if self.bar is not None:
            self.bar.start()
        if self.timer is not None:
            self.timer.start()
        return self

    def __exit__(self, *exc) -> None:
        with self.lock:
            self.started = True  # no start line after the run ended (or failed)
        if self.timer is not None:
            self.timer.cancel()
        if self.bar is not None:
            self.bar.stop()

    def _say_start(self) -> None:
        with self.lock:
            if not self.started and self.start_line is not None:
                self.started = True
                with contextlib.suppress(Exception):  # a closed stderr: the run goes on
                    self._echo(self.start_line)

    def _echo(self, line: str) -> None:
        if self.bar is not None:
            self.bar.console.print(line, markup=False, highlight=False)
        else:
            typer.echo(line, err=True)

    def __call__(self, p) -> None:
        with self.lock:
            self.started = True
        if self.resuming and p.resumed is not None:  # the first report after a resume
            self.resuming = False
            self._echo(f"train {self.label}: resuming from episode {p.resumed}")
        # the seeds train in batches (shards) when there are several; the episode is the
        # earliest of the batches under way
        batch = f" ({p.chunk}/{p.chunks} seed batches done)" if p.chunks > 1 else ""
        info = f"{p.active} learning, {p.solved}/{p.total} solved, mean EMA length {p.recent_mean:5.1f}"
        if self.bar is not None:
            self.bar.update(self.task, completed=p.episode, info=info + batch)
            return
        key = (p.chunk, p.episode // self.every, p.active == 0)
        now = time.monotonic()
        if key == self.last_key and now - self.last_time < self.PLAIN_SECONDS:
            return
        line = f"train {self.label}: episode {p.episode}/{p.max_episodes}{batch}, {info}"
        if line != self.last_line:
            typer.echo(line, err=True)
            self.last_line, self.last_key, self.last_time = line, key, now


def _start_line(label: str, n_seeds: int, params, checkpoint: Path | None = None) -> str:
    """What train does before its first episode (resuming, compiling, starting workers)."""
    import os

    if params.executor == "ray":
        where = "on Ray (connecting to RAY_ADDRESS, or starting a local Ray instance)"
    else:
        try:
            cores = len(os.sched_getaffinity(0))
        except AttributeError:  # pragma: no cover - not Linux
            cores = os.cpu_count() or 1
        workers = min(params.workers or max(1, cores // params.threads), n_seeds)
        where = f"starting up to {workers} worker processes" if workers > 1 else "in this process"
    load = "compiling kernels" if params.backend == "compiled" else "setting up"
    resume = f"resuming the interrupted run in {checkpoint}; " if checkpoint is not None else ""
    return f"train {label}: {resume}{load}, {where}; progress starts with the first episode"


@app.command(cls=_Command)
@handles_bad_input
@with_params_options(TrainParams, skip=("gammas", "seeds"))
def train(
    gamma: float = typer.Option(..., "--gamma", parser=ascii_float, help="Discount factor gamma in [0, 1]."),
    seeds: Optional[str] = typer.Option(None, "--seeds", help="Seeds like '0-9' or '0,3,7', each once.  [default: train.seeds; at gamma = 1, up to train.gamma1_seeds]"),
    seed: Optional[int] = typer.Option(None, "--seed", parser=ascii_int, help="A single seed (instead of --seeds)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output directory.  [default: data/train/gamma-G]"),
    seed_set: str = typer.Option("first", "--seed-set", help="Default seeds: first (train.seeds) or fresh (report.fresh_seeds, disjoint from them; default output data/fresh/train/gamma-G)."),
    params_path: Optional[Path] = PARAMS_OPTION,
    resume: bool = typer.Option(True, "--resume/--no-resume", help="Resume from the checkpoint of an interrupted run of the same command."),
    fresh: bool = typer.Option(False, "--fresh", help="Discard an existing checkpoint (of any configuration) and start over."),
    overrides: dict = {},
) -> None:
    """Train REINFORCE (Algorithm 2) for one gamma over many seeds at once.

    Progress goes to stderr: episode, learners still learning, seeds solved, and the
    mean EMA length, the mean over seeds of each learner's running reward (0.05 x episode
    length + 0.95 x its previous value; 200 is a perfect run)."""
    with interruptible("train") as interrupt:
        check_gamma(gamma, "--gamma")
        if seeds is not None and seed is not None:
            raise BadInput("give --seeds or --seed, not both")
        if seed is not None:
            check_seeds([seed], "--seed")
        if seed_set not in ("first", "fresh"):
            raise BadInput(f"--seed-set {seed_set!r} is not allowed; allowed: first, fresh")
        resolved = resolve_params(params_path, "train", overrides)
        params = resolved.train
        default = params.seeds_for(gamma) if seed_set == "first" else resolved.report.fresh_seeds_for(params, gamma)
        seed_list = [seed] if seed is not None else parse_seeds(seeds) if seeds is not None else default
        out = out or Path("data/fresh/train" if seed_set == "fresh" else "data/train") / gamma_dirname(gamma)

        label = f"gamma={gamma} x{len(seed_list)} seeds"
        started = time.perf_counter()
        from cpreplicate.reinforce import checkpoint_path, train as run_train

        ckpt = checkpoint_path(out)
        resuming = resume and not fresh and ckpt.is_file()
        start_line = _start_line(label, len(seed_list), params, ckpt if resuming else None)
        with _Reporter(label, params.max_episodes, resuming, start_line) as reporter:
            summary = run_train(gamma, seed_list, params, out, progress=reporter, resume=resume, fresh=fresh,
                                interrupt=interrupt)
    runs = summary["seeds"].values()
    solved = sorted(v["solved_gym"] for v in runs if v["solved_gym"] is not None)
    when = _solved_median(solved)
    diverged = sum(v["stopped"] == "diverged" for v in runs)
    typer.echo(
        f"gamma={gamma}: {len(solved)}/{len(runs)} seeds met Gym's rule{when}"
        + (f"; {diverged} diverged (non-finite parameters)" if diverged else "")
        + f"; {time.perf_counter() - started:.1f} s; wrote {out}"
    )


def _solved_median(solved: list[int]) -> str:
    """The median over the seeds that solved only (the upper median of an even count, as
    before), named so: the report's median ranks unsolved seeds last, over all seeds."""
    if not solved:
        return ""
    return f" (median of the {len(solved)} that solved: {solved[len(solved) // 2]} episodes before solve)"


# ---------------------------------------------------------------------------- evaluate
@app.command(cls=_Command)
@handles_bad_input
@with_params_options(EvaluateParams)
def evaluate(
    gamma: Optional[float] = typer.Option(None, "--gamma", parser=ascii_float, help="Evaluate data/train/gamma-G."),
    policy: Optional[Path] = typer.Option(None, "--policy", help="Evaluate one policy.pt instead."),
    train_dir: Optional[Path] = typer.Option(
        None, "--train-dir",
        help="Training run to evaluate; its summary.json gives gamma if --gamma is not given.  [default: data/train/gamma-G]"),
    out: Optional[Path] = typer.Option(None, "--out", help="Output JSON file.  [default: data/eval/gamma-G.json; none with --policy]"),
    params_path: Optional[Path] = PARAMS_OPTION,
    overrides: dict = {},
) -> None:
    """100-trial evaluation of trained policies, sampled and greedy."""
    from cpreplicate.files import check_output_file, output_lock

    params = resolve_params(params_path, "evaluate", overrides)
    p = params.evaluate
    if policy is not None and (gamma is not None or train_dir is not None):
        raise BadInput("give exactly one of --gamma G or --policy PATH (--policy evaluates one file, without --train-dir)")
    if policy is None and gamma is None and train_dir is None:
        raise BadInput("give exactly one of --gamma G or --policy PATH (or --train-dir DIR, whose summary.json gives gamma)")
    if policy is not None:
        if out is not None:
            check_output_file(out)
        from cpreplicate.evaluate import evaluate_single

        with output_lock(out) if out is not None else contextlib.nullcontext():
            result = evaluate_single(policy, trials=p.trials, mode=p.mode, seed=p.seed, out=out)
        for m, r in result["modes"].items():
            typer.echo(f"{policy} [{m}]: {r['mean']:.2f} ± {r['std']:.2f} over {p.trials} trials (perfect {r['perfect_fraction']:.0%})")
        if out is not None:
            typer.echo(f"wrote {out}")
        return
    if gamma is not None:
        check_gamma(gamma, "--gamma")
    if out is not None:
        check_output_file(out)
    if train_dir is not None:  # the run says its gamma
        from cpreplicate.rundata import read_summary

        recorded = read_summary(train_dir).gamma
        if gamma is not None and float(gamma) != recorded:
            raise BadInput(f"--gamma {gamma} contradicts {train_dir / 'summary.json'}, which records gamma "
                           f"{recorded!r}; drop --gamma or give --gamma {recorded!r}")
        gamma = recorded
    assert gamma is not None  # given, or read from the run's summary.json above
    name = gamma_dirname(gamma)
    train_dir = train_dir or Path("data/train") / name
    gammas = params.train.gammas
    if not train_dir.exists() and float(gamma) not in gammas:
        allowed = ", ".join(repr(float(g)) for g in gammas)
        raise BadInput(f"--gamma {gamma} is not in train.gammas ({allowed}) and {train_dir} does not exist")
    out = check_output_file(out or Path("data/eval") / f"{name}.json")
    from cpreplicate.evaluate import evaluate_run

    with output_lock(out):  # a second evaluate onto the same file refuses
        result = evaluate_run(train_dir, gamma, trials=p.trials, mode=p.mode, seed=p.seed, out=out)
    for m, r in result["modes"].items():
        a = r["across_seeds"]
        typer.echo(
            f"gamma={gamma} [{m}]: mean over {a['n']} seeds {a['mean']:.2f} (95% CI {a['ci95'][0]:.2f}-{a['ci95'][1]:.2f}), median {a['median']:.2f}"
        )
    typer.echo(f"wrote {out}")


# ------------------------------------------------------------------------------ leader
@app.command(cls=_Command)
@handles_bad_input
@with_params_options(LeaderParams, skip=("configs", "leaderboard", "zoo", "ppo"))
def leader(
    configs: Optional[str] = typer.Option(
        None, "--configs", help="Configurations, comma-separated: leaderboard, zoo, ppo.  [default: leader.configs]"),
    steps: Optional[int] = typer.Option(
        None, "--steps", parser=ascii_int,
        help="Step budget of every configuration, instead of leader.<config>.total_timesteps (quick runs)."),
    out: Path = typer.Option(Path("data/leader"), "--out", help="Output directory."),
    fresh: bool = typer.Option(False, "--fresh", help="Discard the runs an interrupted stage kept and start over."),
    params_path: Optional[Path] = PARAMS_OPTION,
    overrides: dict = {},
) -> None:
    """Train the Gym leaderboard's DQN, zoo's DQN and PPO (stable-baselines3) on REINFORCE's seeds; evaluate them alike."""
    with interruptible("leader") as interrupt:
        params = resolve_params(params_path, "leader", overrides)
        from cpreplicate.leader import parse_configs, run_leader

        names = parse_configs(configs) if configs is not None else None
        started = time.perf_counter()

        def progress(r, done: int, total: int) -> None:
            typer.echo(f"leader {done}/{total}: {r.config} seed {r.seed}: {len(r.steps)} episodes, {sum(r.steps)} "
                       f"steps, stopped {r.stopped}, {r.train_seconds:.1f} s", err=True)

        summaries = run_leader(params, out, configs=names, steps=steps, progress=progress, fresh=fresh,
                               interrupt=interrupt)
    for name, s in summaries.items():
        solved = sorted(v["solved_gym"] for v in s["seeds"].values() if v["solved_gym"] is not None)
        when = _solved_median(solved)
        typer.echo(f"{name}: {len(solved)}/{len(s['seeds'])} seeds met Gym's rule{when}")
    typer.echo(f"{time.perf_counter() - started:.1f} s; wrote {out}")


# --------------------------------------------------------------------------- sensitivity
@app.command(cls=_Command)
@handles_bad_input
@with_params_options(SensitivityParams, skip=("cells", "default", "sweep", "pilot"))
def sensitivity(
    out: Path = typer.Option(Path("data/sensitivity"), "--out", help="Output directory."),
    fresh: bool = typer.Option(False, "--fresh", help="Discard the work of an interrupted study and start over."),
    params_path: Optional[Path] = PARAMS_OPTION,
    overrides: dict = {},
) -> None:
    """Train the grid of sensitivity.cells, evaluate every stop rule's policy, score each cell against the paper."""
    with interruptible("sensitivity") as interrupt:
        params = resolve_params(params_path, "sensitivity", overrides)
        from cpreplicate.analysis.loading import load_published, load_reference_timing
        from cpreplicate.sensitivity import run_study

        started = time.perf_counter()
        published = load_published(Path(params.report.published))
        timing = load_reference_timing(Path(params.report.reference_timing))
        scores = run_study(params, out, published, timing, params.report.confidence,
                           progress=lambda msg: typer.echo(f"sensitivity: {msg}", err=True), fresh=fresh,
                           interrupt=interrupt)
    typer.echo(f"best cell at gamma = 1: {scores['best']}; {time.perf_counter() - started:.1f} s; wrote {out}")


# ------------------------------------------------------------------------ figures/report
@contextlib.contextmanager
def _removed_if_left_empty(out_dir: Path) -> Iterator[None]:
    """A directory the block was to create is not left behind empty when it fails."""
    import os

    existed = os.path.lexists(out_dir)
    try:
        yield
    except BaseException:
        if not existed:
            with contextlib.suppress(OSError):
                out_dir.rmdir()  # only if empty
        raise


@app.command(cls=_Command)
@handles_bad_input
@with_params_options(FiguresParams)
def figures(
    data_dir: Path = typer.Option(Path("data"), "--data-dir",
                                  help="Pipeline outputs to draw (train/, eval/, baseline/, leader/, sensitivity/); read only."),
    out_dir: Optional[Path] = typer.Option(None, "--out-dir", "--out",
                                           help="Where the PNG and PDF files and manifest.json go.  [default: paper/figures]"),
    plots_dir: Optional[Path] = typer.Option(
        None, "--plots-dir",
        help="Where the all-seeds learning curves go as CSV (dvc plots).  [default: data/plots; OUT_DIR/plots with --out-dir]"),
    gammas: Optional[str] = typer.Option(
        None, "--gammas",
        help="Gammas to draw, comma-separated; each needs DATA_DIR/train/gamma-G/curves.csv.  "
             "[default: train.gammas]"),
    allow_partial: bool = typer.Option(
        False, "--allow-partial",
        help="Draw what the data present allow when an input is missing (a gamma's training run or "
             "evaluation, a baseline, the leader runs, the sensitivity scores), instead of refusing."),
    params_path: Optional[Path] = PARAMS_OPTION,
    overrides: dict = {},
) -> None:
    """Render the paper's Figures 4 and 5 and the extra figures (PNG and PDF)."""
    from cpreplicate.files import FIGURES, check_output_dir, output_lock

    p = resolve_params(params_path, "figures", overrides)
    if plots_dir is None:
        plots_dir = out_dir / "plots" if out_dir is not None else Path("data/plots")
    out_dir = out_dir if out_dir is not None else Path("paper/figures")
    check_output_dir(out_dir, "--out-dir", kind=FIGURES)  # writes only into a figures directory
    check_output_dir(plots_dir, "--plots-dir")
    wanted = parse_gammas(gammas) if gammas is not None else [float(g) for g in p.train.gammas]
    from cpreplicate.figures import needed_inputs, present_gammas, render_figures

    present = present_gammas(data_dir, wanted)
    absent = [g for g in wanted if g not in present]
    if absent and gammas is not None:
        raise BadInput(f"--gammas {gammas!r}: no learning curves for gamma {', '.join(map(repr, absent))} "
                       f"({data_dir / 'train' / 'gamma-G' / 'curves.csv'}); present: "
                       f"{', '.join(map(repr, present_gammas(data_dir, _all_gammas(data_dir)))) or 'none'}")
    missing = needed_inputs(data_dir, wanted, p)
    if missing and allow_partial:
        typer.echo(f"figures: --allow-partial: drawing without {'; '.join(map(str, missing))}", err=True)
    with output_lock(out_dir, "--out-dir"), _removed_if_left_empty(out_dir):
        paths = render_figures(data_dir=data_dir, out_dir=out_dir, window=p.figures.window,
                               gammas=wanted if gammas is not None else None, plots_dir=plots_dir, params=p,
                               allow_partial=allow_partial)
    images = [q for q in paths if q.suffix in (".png", ".pdf")]
    csvs = [q for q in paths if q.suffix == ".csv"]
    for q in paths:
        typer.echo(f"wrote {q}")
    typer.echo(f"wrote {len(images)} figure files ({len({q.stem for q in images})} figures, PNG and PDF) "
               f"and manifest.json to {out_dir}")
    if csvs:
        typer.echo(f"wrote {len(csvs)} CSV files for dvc plots (learning curves, solved shares) to {plots_dir}")


def parse_gammas(spec: str) -> list[float]:
    """'1.0,0.99' -> [1.0, 0.99]: each an ASCII number in [0, 1], each once."""
    allowed = "comma-separated numbers in [0, 1], each once, like '1.0,0.99'"
    out: list[float] = []
    for part in spec.split(","):
        if not _FLOAT.fullmatch(part.strip()):
            raise BadInput(f"--gammas {spec!r}: {part.strip()!r} is not a number; expected {allowed}")
        g = float(part)
        if not 0 <= g <= 1:
            raise BadInput(f"--gammas {spec!r}: {g!r} is outside [0, 1]; expected {allowed}")
        if g in out:
            raise BadInput(f"--gammas {spec!r}: {g!r} appears twice; expected {allowed}")
        out.append(g)
    return out


def _all_gammas(data_dir: Path) -> list[float]:
    from cpreplicate.rundata import RunData

    return RunData(data_dir).gammas()


@app.command(cls=_Command)
@handles_bad_input
def report(
    data_dir: Path = typer.Option(Path("data"), "--data-dir", help="Pipeline outputs to report on; read only."),
    paper_dir: Path = typer.Option(Path("paper"), "--paper-dir",
                                   help="Holds templates/, figures/ and published.yaml; report.md, report.tex and the per-seed "
                                        "seeds.md, seeds.tex go here."),
    gammas: Optional[str] = typer.Option(
        None, "--gammas", help="Gammas to report on, comma-separated.  [default: train.gammas]"),
    allow_partial: bool = typer.Option(
        False, "--allow-partial",
        help="Write the report when an input is missing (a gamma's training run or evaluation, a baseline, the "
             "leader runs, the sensitivity scores, the figures), each claim without data marked not tested and "
             "the top saying so, instead of refusing."),
    params_path: Optional[Path] = PARAMS_OPTION,
) -> None:
    """Render paper/report.md and paper/report.tex (published vs reproduced, with verdicts) and the per-seed paper/seeds.md, seeds.tex."""
    from cpreplicate.config import resolve_params_path
    from cpreplicate.files import check_output_dir

    check_output_dir(paper_dir, "--paper-dir")
    wanted = parse_gammas(gammas) if gammas is not None else None
    from cpreplicate.report import render_report

    for path in render_report(data_dir=data_dir, paper_dir=paper_dir, params_path=resolve_params_path(params_path),
                              gammas=wanted, allow_partial=allow_partial):
        typer.echo(f"wrote {path}")


# ---------------------------------------------------------------------------- gradcheck
@app.command(cls=_Command)
@handles_bad_input
def gradcheck(
    episodes: int = typer.Option(3, "--episodes", parser=ascii_int, help="Episodes to record with a random policy (>= 1)."),
    seed: int = typer.Option(0, "--seed", parser=ascii_int, help="Seed of the network, the environment and the actions."),
) -> None:
    """Check the compiled and the hand-written (Algorithm 1) gradients against autograd."""
    from cpreplicate.gradcheck import format_table, run_gradcheck

    result = run_gradcheck(episodes=episodes, seed=seed)
    typer.echo(format_table(result))
    if not result["ok"]:
        typer.echo(f"a gradient disagrees with autograd beyond its tolerance ({result['tolerance']:.0e} float64, "
                   f"{result['tolerance_float32']:.0e} float32)", err=True)
        raise typer.Exit(1)


# ---------------------------------------------------------------------------- verify
@app.command(cls=_Command)
@handles_bad_input
def verify(
    update: bool = typer.Option(False, "--update", help="Rewrite the committed fingerprints with this machine's (after a change that moves the arithmetic on purpose)."),
) -> None:
    """Check that this machine reproduces the committed arithmetic (a small training slice, in seconds)."""
    from cpreplicate.verify import verify as run_verify

    ok, lines = run_verify(update=update)
    for line in lines:
        typer.echo(line)
    if not ok:
        raise typer.Exit(1)
