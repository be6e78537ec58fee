"""What the commands share: options generated from the params schema (with the defaults
params.yaml gives them in --help), ASCII number and seed parsing, and the one-line
error handling every command has (BadInput and OSError -> one line on stderr, exit 2 or 1;
a signal -> its exit code)."""

from __future__ import annotations

import contextlib
import functools
import inspect
import re
import sys
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Optional

import typer
from typer.core import TyperCommand, TyperGroup, TyperOption

from cpreplicate.dataio.config import check_seeds, MAX_SEED, MAX_SEEDS
from cpreplicate.errors import BadInput

if TYPE_CHECKING:
    from pydantic import BaseModel

    from cpreplicate.signals import InterruptFlag




class OneLineErrors(TyperGroup):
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


class Command(TyperCommand):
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
    from cpreplicate.dataio.config import load_params, resolve_params_path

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
INT = re.compile(r"[+-]?[0-9]+", re.ASCII)
FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:inf|infinity|nan)", re.ASCII | re.I)


def ascii_int(text: str | int) -> int:
    if isinstance(text, int):  # a default, not typed by anyone
        return text
    if not INT.fullmatch(text.strip()):
        raise typer.BadParameter(f"{text!r} is not an integer (ASCII digits only)")
    return int(text)


def ascii_float(text: str | float) -> float:
    if isinstance(text, (int, float)):
        return float(text)
    if not FLOAT.fullmatch(text.strip()):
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
    from cpreplicate.dataio.config import Params

    [block] = [n for n, f in Params.model_fields.items() if f.annotation is model]
    return block


def with_params_options(model: type[BaseModel], skip: tuple[str, ...] = ()) -> Callable:
    """Give a command one option per field of a params block (pydantic model): the type,
    the allowed values and the help text all come from the model, so `--help` lists every
    choice of params.yaml, and shows the value params.yaml gives as the default
    (`Command`). The command receives the options that were given as `overrides: dict`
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
        # the default is shown when --help is formatted (Command.format_help)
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
    from cpreplicate.dataio.config import load_params, validate_block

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
