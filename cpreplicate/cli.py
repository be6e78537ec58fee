"""The `cpreplicate` command line: one command per pipeline stage.

Each command only parses options, calls a plain function (which tests call directly) and
prints. Bad input raises `BadInput` in those functions before anything is written; here
it becomes one line on stderr and exit code 2. Heavy imports (torch, matplotlib) happen
inside the commands so that `--help` stays fast.
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path
from typing import Callable, Optional

import typer

from cpreplicate import __version__
from cpreplicate.config import check_gamma, gamma_dirname
from cpreplicate.errors import BadInput

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Replicate 'Using the REINFORCE Algorithm to Solve the Cartpole Problem', one stage per command.",
)

PARAMS_OPTION = typer.Option(Path("params.yaml"), "--params", help="params.yaml to read defaults from.")


def fail(message: str) -> None:
    typer.echo(f"Error: {message}", err=True)
    raise typer.Exit(2)


def handles_bad_input(fn: Callable) -> Callable:
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except BadInput as exc:
            fail(str(exc))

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


def parse_seeds(spec: str) -> list[int]:
    """'0-9' -> 0..9, '0,3,7' -> [0, 3, 7], '0-2,5' -> [0, 1, 2, 5] (sorted, no repeats)."""
    seeds: set[int] = set()
    allowed = "a list like '0-9', '0,3,7' or '0-2,5' of integers >= 0"
    for part in spec.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        if not (lo.isdigit() and (not sep or hi.isdigit())):
            raise BadInput(f"--seeds {spec!r} is malformed; expected {allowed}")
        a, b = int(lo), int(hi) if sep else int(lo)
        if b < a:
            raise BadInput(f"--seeds {spec!r} has a descending range {part!r}; expected {allowed}")
        seeds.update(range(a, b + 1))
    return sorted(seeds)


# ---------------------------------------------------------------------------- baseline
@app.command()
@handles_bad_input
def baseline(
    controller: str = typer.Option("paper", "--controller", help="paper | pole-and-cart | lqr"),
    trials: Optional[int] = typer.Option(None, "--trials", help="Episodes to run (>= 1) [default: baseline.trials, 100]."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Base seed; trial i resets with a seed derived from (seed, i) [default: baseline.seed, 0]."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output directory [default: data/baseline/CONTROLLER]."),
    params_path: Path = PARAMS_OPTION,
) -> None:
    """Run a physics controller on CartPole-v0 (the paper's Section 3.1 baseline and stronger ones)."""
    from cpreplicate.baseline import run_baseline, summary_line
    from cpreplicate.config import load_params

    p = load_params(params_path).baseline
    trials = p.trials if trials is None else trials
    seed = p.seed if seed is None else seed
    metrics = run_baseline(controller, trials=trials, seed=seed, out=out)
    typer.echo(summary_line(metrics))


# ------------------------------------------------------------------------------- train
class _Reporter:
    """A rich progress bar on a terminal; plain log lines every ~5% otherwise."""

    def __init__(self, label: str, max_episodes: int) -> None:
        self.label, self.max_episodes = label, max_episodes
        self.tty = sys.stderr.isatty()
        self.every = max(1, max_episodes // 20)
        self.bar = None
        if self.tty:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self.bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(bar_width=20),
                MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"),
                TimeElapsedColumn(),
                transient=False,
            )
            self.task = self.bar.add_task(label, total=max_episodes, info="")

    def __enter__(self) -> "_Reporter":
        if self.bar is not None:
            self.bar.start()
        return self

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.stop()

    def __call__(self, p) -> None:
        info = f"running reward {p.recent_mean:5.1f}, solved {p.solved}/{p.total}"
        if self.bar is not None:
            self.bar.update(self.task, completed=p.episode, info=info)
        elif p.episode % self.every == 0 or p.active == 0:
            typer.echo(f"train {self.label}: episode {p.episode}/{p.max_episodes}, {info}, still learning {p.active}", err=True)


@app.command()
@handles_bad_input
def train(
    gamma: float = typer.Option(..., "--gamma", help="Discount factor gamma in [0, 1]."),
    seeds: Optional[str] = typer.Option(None, "--seeds", help="Seeds like '0-9' or '0,3,7' [default: train.seeds]."),
    seed: Optional[int] = typer.Option(None, "--seed", help="A single seed (instead of --seeds)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output directory [default: data/train/gamma-G]."),
    params_path: Path = PARAMS_OPTION,
    optimizer: Optional[str] = typer.Option(None, "--optimizer", help="adam | sgd"),
    lr: Optional[float] = typer.Option(None, "--lr", help="Learning rate (> 0)."),
    normalize_returns: Optional[bool] = typer.Option(None, "--normalize-returns/--no-normalize-returns"),
    dropout: Optional[float] = typer.Option(None, "--dropout", help="Dropout after the hidden layer, in [0, 1)."),
    max_episodes: Optional[int] = typer.Option(None, "--max-episodes", help="Episode budget per seed (>= 1)."),
    stop: Optional[str] = typer.Option(None, "--stop", help="gym | ema | none"),
    threads: Optional[int] = typer.Option(None, "--threads", help="torch threads (>= 1)."),
    checkpoint_every: Optional[int] = typer.Option(None, "--checkpoint-every", help="Episodes between checkpoints."),
    backend: Optional[str] = typer.Option(None, "--backend", help="torch | numpy (hand-written backprop)."),
    dtype: Optional[str] = typer.Option(None, "--dtype", help="float32 | float64"),
    resume: bool = typer.Option(True, "--resume/--no-resume", help="Resume from a matching checkpoint."),
) -> None:
    """Train REINFORCE (Algorithm 2) for one gamma over many seeds at once."""
    from cpreplicate.config import TrainParams, load_params, validate_block

    check_gamma(gamma, "--gamma")
    if seeds is not None and seed is not None:
        raise BadInput("give --seeds or --seed, not both")
    if seed is not None and seed < 0:
        raise BadInput(f"--seed {seed} is not allowed; seeds are integers >= 0")
    base = load_params(params_path).train.model_dump()
    overrides = {
        "optimizer": optimizer, "lr": lr, "normalize_returns": normalize_returns, "dropout": dropout,
        "max_episodes": max_episodes, "stop": stop, "threads": threads, "checkpoint_every": checkpoint_every,
        "backend": backend, "dtype": dtype,
    }  # fmt: skip
    base.update({k: v for k, v in overrides.items() if v is not None})
    params = validate_block(TrainParams, base, "train")
    seed_list = [seed] if seed is not None else parse_seeds(seeds) if seeds is not None else list(params.seeds)
    out = out or Path("data/train") / gamma_dirname(gamma)

    from cpreplicate.reinforce import Interrupted, train as run_train

    label = f"gamma={gamma} x{len(seed_list)} seeds"
    started = time.perf_counter()
    try:
        with _Reporter(label, params.max_episodes) as reporter:
            summary = run_train(gamma, seed_list, params, out, progress=reporter, resume=resume)
    except Interrupted as exc:
        typer.echo(f"{exc}. Run the same command again to resume.", err=True)
        raise typer.Exit(130)
    solved = sorted(v["solved_gym"] for v in summary["seeds"].values() if v["solved_gym"] is not None)
    when = f" (median among them: {solved[len(solved) // 2]} episodes before solve)" if solved else ""
    typer.echo(
        f"gamma={gamma}: {len(solved)}/{len(summary['seeds'])} seeds met Gym's rule{when}; "
        f"{time.perf_counter() - started:.1f} s; wrote {out}"
    )


# ---------------------------------------------------------------------------- evaluate
@app.command()
@handles_bad_input
def evaluate(
    gamma: Optional[float] = typer.Option(None, "--gamma", help="Evaluate data/train/gamma-G."),
    policy: Optional[Path] = typer.Option(None, "--policy", help="Evaluate one policy.pt instead."),
    trials: Optional[int] = typer.Option(None, "--trials", help="Episodes per seed and mode [default: evaluate.trials]."),
    mode: Optional[str] = typer.Option(None, "--mode", help="sample | greedy | both [default: evaluate.mode]."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Evaluation seed [default: evaluate.seed]."),
    train_dir: Optional[Path] = typer.Option(None, "--train-dir", help="[default: data/train/gamma-G]"),
    out: Optional[Path] = typer.Option(None, "--out", help="[default: data/eval/gamma-G.json]"),
    params_path: Path = PARAMS_OPTION,
) -> None:
    """100-trial evaluation of trained policies, sampled and greedy."""
    from cpreplicate.config import load_params
    from cpreplicate.evaluate import evaluate_run, evaluate_single

    p = load_params(params_path)
    trials = p.evaluate.trials if trials is None else trials
    mode = p.evaluate.mode if mode is None else mode
    seed = p.evaluate.seed if seed is None else seed
    if (gamma is None) == (policy is None):
        raise BadInput("give exactly one of --gamma G or --policy PATH")
    if policy is not None:
        result = evaluate_single(policy, trials=trials, mode=mode, seed=seed, out=out)
        for m, r in result["modes"].items():
            typer.echo(f"{policy} [{m}]: {r['mean']:.2f} ± {r['std']:.2f} over {trials} trials (perfect {r['perfect_fraction']:.0%})")
        return
    name = gamma_dirname(gamma)
    train_dir = train_dir or Path("data/train") / name
    if not train_dir.exists() and float(gamma) not in [float(g) for g in p.train.gammas]:
        allowed = ", ".join(repr(float(g)) for g in p.train.gammas)
        raise BadInput(f"--gamma {gamma} is not in train.gammas ({allowed}) and {train_dir} does not exist")
    result = evaluate_run(train_dir, gamma, trials=trials, mode=mode, seed=seed, out=out or Path("data/eval") / f"{name}.json")
    for m, r in result["modes"].items():
        a = r["across_seeds"]
        typer.echo(
            f"gamma={gamma} [{m}]: mean over {a['n']} seeds {a['mean']:.2f} (95% CI {a['ci95'][0]:.2f}-{a['ci95'][1]:.2f}), median {a['median']:.2f}"
        )


# ------------------------------------------------------------------------ figures/report
@app.command()
@handles_bad_input
def figures(
    data_dir: Path = typer.Option(Path("data"), "--data-dir"),
    out_dir: Path = typer.Option(Path("paper/figures"), "--out-dir"),
    params_path: Path = PARAMS_OPTION,
) -> None:
    """Render the paper's Figures 4 and 5 and the extra figures (PNG and PDF)."""
    from cpreplicate.config import load_params
    from cpreplicate.figures import render_figures

    p = load_params(params_path)
    paths = render_figures(data_dir=data_dir, out_dir=out_dir, window=p.figures.window, gammas=list(p.train.gammas))
    typer.echo(f"wrote {len(paths)} figure files to {out_dir}")


@app.command()
@handles_bad_input
def report(
    data_dir: Path = typer.Option(Path("data"), "--data-dir"),
    paper_dir: Path = typer.Option(Path("paper"), "--paper-dir"),
    params_path: Path = PARAMS_OPTION,
) -> None:
    """Render paper/report.md and paper/report.tex: published vs reproduced, with verdicts."""
    from cpreplicate.report import render_report

    for path in render_report(data_dir=data_dir, paper_dir=paper_dir, params_path=params_path):
        typer.echo(f"wrote {path}")


# ---------------------------------------------------------------------------- gradcheck
@app.command()
@handles_bad_input
def gradcheck(
    episodes: int = typer.Option(3, "--episodes", help="Episodes to record with a random policy (>= 1)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the network, the environment and the actions."),
) -> None:
    """Check the hand-written backprop (Algorithm 1) against autograd and finite differences."""
    from cpreplicate.gradcheck import format_table, run_gradcheck

    result = run_gradcheck(episodes=episodes, seed=seed)
    typer.echo(format_table(result))
    if not result["ok"]:
        typer.echo("hand-written gradient disagrees with autograd beyond 1e-10", err=True)
        raise typer.Exit(1)


if __name__ == "__main__":  # pragma: no cover
    app()
