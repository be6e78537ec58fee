"""The `cpreplicate` command line: one command per pipeline stage.

Each command only parses options, calls a plain function (which tests call directly) and
prints. Bad input raises `BadInput` in those functions before anything is written; here
it becomes one line on stderr and exit code 2. Heavy imports (torch, matplotlib) happen
inside the commands so that `--help` stays fast.
"""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Iterator, Optional

import typer

from cpreplicate import __version__
from cpreplicate.dataio.config import (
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
from cpreplicate.options import (FLOAT, PARAMS_OPTION, Command, OneLineErrors, ascii_float, ascii_int, handles_bad_input,
                                 interruptible, parse_seeds, resolve_params, with_params_options)

if TYPE_CHECKING:

    pass




app = typer.Typer(
    cls=OneLineErrors,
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

def _version(value: bool) -> None:
    if value:
        typer.echo(f"cpreplicate {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """Replicate the paper: baseline -> train -> evaluate -> figures -> report (`dvc repro` runs them all)."""



@app.command(cls=Command)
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
    from cpreplicate.stages.baseline import run_baseline, summary_line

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


@app.command(cls=Command)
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
        from cpreplicate.engine.checkpoints import checkpoint_path
        from cpreplicate.engine.reinforce import train as run_train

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
@app.command(cls=Command)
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
    from cpreplicate.dataio.files import check_output_file, output_lock

    params = resolve_params(params_path, "evaluate", overrides)
    p = params.evaluate
    if policy is not None and (gamma is not None or train_dir is not None):
        raise BadInput("give exactly one of --gamma G or --policy PATH (--policy evaluates one file, without --train-dir)")
    if policy is None and gamma is None and train_dir is None:
        raise BadInput("give exactly one of --gamma G or --policy PATH (or --train-dir DIR, whose summary.json gives gamma)")
    if policy is not None:
        if out is not None:
            check_output_file(out)
        from cpreplicate.stages.evaluate import evaluate_single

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
        from cpreplicate.dataio.rundirs import read_summary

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
    from cpreplicate.stages.evaluate import evaluate_run

    with output_lock(out):  # a second evaluate onto the same file refuses
        result = evaluate_run(train_dir, gamma, trials=p.trials, mode=p.mode, seed=p.seed, out=out)
    for m, r in result["modes"].items():
        a = r["across_seeds"]
        typer.echo(
            f"gamma={gamma} [{m}]: mean over {a['n']} seeds {a['mean']:.2f} (95% CI {a['ci95'][0]:.2f}-{a['ci95'][1]:.2f}), median {a['median']:.2f}"
        )
    typer.echo(f"wrote {out}")


# ------------------------------------------------------------------------------ leader
@app.command(cls=Command)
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
        from cpreplicate.stages.leader import parse_configs, run_leader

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
@app.command(cls=Command)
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
        from cpreplicate.stages.sensitivity import run_study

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


@app.command(cls=Command)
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
    from cpreplicate.dataio.files import FIGURES, check_output_dir, output_lock

    p = resolve_params(params_path, "figures", overrides)
    if plots_dir is None:
        plots_dir = out_dir / "plots" if out_dir is not None else Path("data/plots")
    out_dir = out_dir if out_dir is not None else Path("paper/figures")
    check_output_dir(out_dir, "--out-dir", kind=FIGURES)  # writes only into a figures directory
    check_output_dir(plots_dir, "--plots-dir")
    wanted = parse_gammas(gammas) if gammas is not None else [float(g) for g in p.train.gammas]
    from cpreplicate.stages.figures import needed_inputs, present_gammas, render_figures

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
        if not FLOAT.fullmatch(part.strip()):
            raise BadInput(f"--gammas {spec!r}: {part.strip()!r} is not a number; expected {allowed}")
        g = float(part)
        if not 0 <= g <= 1:
            raise BadInput(f"--gammas {spec!r}: {g!r} is outside [0, 1]; expected {allowed}")
        if g in out:
            raise BadInput(f"--gammas {spec!r}: {g!r} appears twice; expected {allowed}")
        out.append(g)
    return out


def _all_gammas(data_dir: Path) -> list[float]:
    from cpreplicate.dataio.rundata import RunData

    return RunData(data_dir).gammas()


@app.command(cls=Command)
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
    from cpreplicate.dataio.config import resolve_params_path
    from cpreplicate.dataio.files import check_output_dir

    check_output_dir(paper_dir, "--paper-dir")
    wanted = parse_gammas(gammas) if gammas is not None else None
    from cpreplicate.stages.report import render_report

    for path in render_report(data_dir=data_dir, paper_dir=paper_dir, params_path=resolve_params_path(params_path),
                              gammas=wanted, allow_partial=allow_partial):
        typer.echo(f"wrote {path}")


# ---------------------------------------------------------------------------- gradcheck
@app.command(cls=Command)
@handles_bad_input
def gradcheck(
    episodes: int = typer.Option(3, "--episodes", parser=ascii_int, help="Episodes to record with a random policy (>= 1)."),
    seed: int = typer.Option(0, "--seed", parser=ascii_int, help="Seed of the network, the environment and the actions."),
) -> None:
    """Check the compiled and the hand-written (Algorithm 1) gradients against autograd."""
    from cpreplicate.engine.gradcheck import format_table, run_gradcheck

    result = run_gradcheck(episodes=episodes, seed=seed)
    typer.echo(format_table(result))
    if not result["ok"]:
        typer.echo(f"a gradient disagrees with autograd beyond its tolerance ({result['tolerance']:.0e} float64, "
                   f"{result['tolerance_float32']:.0e} float32)", err=True)
        raise typer.Exit(1)


# ---------------------------------------------------------------------------- verify
@app.command(cls=Command)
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
