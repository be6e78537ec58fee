"""One batch of learners (a shard): their choices, book-keeping and parameter groups, one
episode or a compiled block of episodes at a time, and what a finished learner leaves
(`Finished`, packed as plain data for checkpoints and workers).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import numpy as np

from cpreplicate.dataio.config import STOP_RULES, TrainParams
from cpreplicate.engine import compiled
from cpreplicate.engine.rows import initial_row, ROW
from cpreplicate.engine.stops import RuleState, SNAPSHOT_STOPS
from cpreplicate.engine.streams import Streams
from cpreplicate.engine.update import compute_gradient, episode_returns, EPS, rollout, TorchOptimizer
from cpreplicate.task.cartpole import GYM_WINDOW, MAX_STEPS


@dataclass(frozen=True)
class Choices:
    """The train choices that may differ between the learners of one batch. The rest of
    TrainParams (dtype, dropout, backend, stop, max_episodes) is the batch's own."""

    gamma: float
    optimizer: str
    lr: float
    normalize_returns: bool
    discount_weights: bool

    @classmethod
    def of(cls, gamma: float, p: TrainParams) -> "Choices":
        return cls(float(gamma), p.optimizer, p.lr, p.normalize_returns, p.discount_weights)

    def plain(self) -> list:
        return [self.gamma, self.optimizer, self.lr, self.normalize_returns, self.discount_weights]


CHOICE_KEYS = ("optimizer", "lr", "normalize_returns", "discount_weights")  # TrainParams fields in Choices
Spec = tuple[int, Choices]  # one learner: its seed and its choices


def specs_of(gamma: float, seeds: list[int], params: TrainParams) -> list[Spec]:
    """The learners of `train(gamma, seeds, params, ...)`."""
    return [(int(s), Choices.of(gamma, params)) for s in seeds]


@dataclass
class Learner:
    """Book-keeping of one seed: its curve, its stop rules, whether it still learns."""

    seed: int
    streams: Streams
    choices: Choices
    steps: list[int] = field(default_factory=list)
    rules: RuleState = field(default_factory=RuleState)
    stopped: str | None = None  # a stop rule, "all", "max_episodes" or "diverged"

    @property
    def running(self) -> float:
        return self.rules.running

    def record(self, length: int, stop: str) -> list[str]:
        """Account for an episode of `length` steps; returns the rules that first fired."""
        self.steps.append(length)
        new = self.rules.update(self.steps)
        if stop in self.rules.fired:
            self.stopped = stop
        elif stop == "all" and len(self.rules.fired) == len(STOP_RULES):
            self.stopped = "all"
        return new


# The compiled backend's blocks (Batch.advance): at most BLOCK_EPISODES episodes, and about
# BLOCK_LEARNER_EPISODES learner-episodes (0.1-0.2 s), between the checks for a signal.
BLOCK_EPISODES, BLOCK_LEARNER_EPISODES = 64, 4096


@dataclass
class Finished:
    """What the output files need of a learner that has stopped learning."""

    index: int  # its place in the run's learners (seeds repeat when runs train together)
    seed: int
    steps: np.ndarray  # int16: the length of every episode it played
    stopped: str
    running: float
    row: np.ndarray  # (ROW,) its final parameters
    fired: dict[str, int] = field(default_factory=dict)  # rule -> 1-based episode it first fired
    snapshots: dict[str, np.ndarray] = field(default_factory=dict)  # rule -> parameters then (stop none/all)
    # its policy files' bytes (policy_files), when a driver encoded them while other shards
    # trained; never checkpointed: write_outputs encodes whatever is not here
    files: dict[str, bytes] | None = None


def batch_returns(mask: np.ndarray, choices: list["Choices"]) -> np.ndarray:
    """`episode_returns` of each learner under its own choices (gamma, standardisation,
    gamma^t), computed per group of learners that share them: each row depends on its own
    episode alone, so the grouping changes no bit."""
    kinds = [(c.gamma, c.normalize_returns, c.discount_weights) for c in choices]
    if len(set(kinds)) == 1:
        return episode_returns(mask, *kinds[0])
    out = np.zeros(mask.shape)
    for kind in dict.fromkeys(kinds):
        rows = np.flatnonzero([k == kind for k in kinds])
        out[rows] = episode_returns(mask[rows], *kind)
    return out


def pack_rows(rows: list[np.ndarray], dtype: np.dtype) -> np.ndarray:
    return np.stack(rows) if rows else np.zeros((0, ROW), dtype=dtype)


def pack_snapshots(owners: list[int], snapshots: list[dict[str, np.ndarray]], dtype: np.dtype) -> dict:
    """Rule snapshots of many learners as plain data: owner, rule and row per snapshot."""
    flat = [(o, r, row) for o, snap in zip(owners, snapshots) for r, row in snap.items()]
    return {"owner": [o for o, _, _ in flat], "rule": [r for _, r, _ in flat],
            "rows": pack_rows([row for _, _, row in flat], dtype)}


def unpack_snapshots(packed: dict) -> dict[int, dict[str, np.ndarray]]:
    out: dict[int, dict[str, np.ndarray]] = {}
    for o, r, row in zip(packed["owner"], packed["rule"], packed["rows"]):
        out.setdefault(o, {})[r] = row
    return out


def pack_curves(curves: list) -> dict:
    """Episode lengths of many learners as two arrays (compact, and plain data)."""
    lengths = np.array([len(c) for c in curves], dtype=np.int64)
    flat = np.concatenate([np.asarray(c, dtype=np.int16) for c in curves]) if curves else np.zeros(0, np.int16)
    return {"lengths": lengths, "steps": flat}


def unpack_curves(packed: dict) -> list[np.ndarray]:
    return np.split(packed["steps"], np.cumsum(packed["lengths"])[:-1]) if len(packed["lengths"]) else []


def pack_finished(finished: list[Finished], dtype: np.dtype) -> dict:
    return {
        "index": [f.index for f in finished],
        "seeds": [f.seed for f in finished],
        "stopped": [f.stopped for f in finished],
        "running": [f.running for f in finished],
        "fired": [dict(f.fired) for f in finished],
        "rows": pack_rows([f.row for f in finished], dtype),
        "snapshots": pack_snapshots([f.index for f in finished], [f.snapshots for f in finished], dtype),
        **pack_curves([f.steps for f in finished]),
    }


def unpack_finished(packed: dict) -> list[Finished]:
    curves, snaps = unpack_curves(packed), unpack_snapshots(packed["snapshots"])
    return [
        Finished(i, seed, steps, stopped, running, row, fired, snaps.get(i, {}))
        for i, seed, steps, stopped, running, row, fired in zip(
            packed["index"], packed["seeds"], curves, packed["stopped"], packed["running"], packed["rows"], packed["fired"])
    ]


@dataclass
class Group:
    """The active learners of a batch that share an optimizer and step size: their rows of
    one parameter matrix (in `active` order) and one optimizer over it."""

    optimizer: str
    lr: float
    param: np.ndarray  # (rows, ROW); a TorchOptimizer's own memory, for the torch and numpy backends
    opt: compiled.Optimizer | TorchOptimizer  # the compiled backend's own, else torch's
    active: list[int]  # learner indices, row by row

    @property
    def compiled_opt(self) -> compiled.Optimizer:
        """The compiled backend's optimizer (learn_block's), with its moments as arrays."""
        assert isinstance(self.opt, compiled.Optimizer)
        return self.opt

    @classmethod
    def start(cls, optimizer: str, lr: float, rows: np.ndarray, active: list[int], backend: str) -> "Group":
        if backend == "compiled":
            param = np.array(rows, order="C")
            return cls(optimizer, lr, param, compiled.Optimizer(optimizer, lr, param.shape, param.dtype), active)
        opt = TorchOptimizer.start(optimizer, lr, rows)
        return cls(optimizer, lr, opt.param, opt, active)

    def step(self, grad: np.ndarray) -> None:
        """One update of every row by its gradient."""
        if isinstance(self.opt, compiled.Optimizer):
            self.opt.step(self.param, grad)
        else:
            self.opt.step(grad)

    def state(self) -> dict:
        return {"optimizer": self.optimizer, "lr": self.lr, "active": list(self.active),
                "param": self.param.copy(), "state": self.opt.state()}

    @classmethod
    def restore(cls, st: dict, backend: str) -> "Group":
        name, lr, active = st["optimizer"], st["lr"], list(st["active"])
        if backend == "compiled":
            return cls(name, lr, np.array(st["param"], order="C"), compiled.Optimizer.restore(name, lr, st["state"]), active)
        opt = TorchOptimizer.restore(name, lr, st["param"], st["state"])
        return cls(name, lr, opt.param, opt, active)

    def compact(self, keep: list[int]) -> None:
        """Keep rows `keep` only (stopped learners leave the matrix and the optimizer state)."""
        if isinstance(self.opt, compiled.Optimizer):
            self.param, self.opt = self.param[keep], self.opt.select(keep)  # fancy indexing: a C-contiguous copy
        else:
            self.opt = self.opt.select(keep)
            self.param = self.opt.param
        self.active = [self.active[j] for j in keep]


class Batch:
    """The learners of one shard. Learners that differ in their Choices train together:
    one rollout and one gradient for all, then each Group's optimizer steps its rows (a
    learner's result never depends on its batch-mates: see the module docstring). A
    learner that stops leaves its group, its final parameters kept in `final_rows`."""

    def __init__(self, learners: list[Learner], final_rows: np.ndarray, groups: list[Group], episode: int,
                 snapshots: dict[int, dict[str, np.ndarray]] | None = None):
        self.learners, self.final_rows, self.groups, self.episode = learners, final_rows, groups, episode
        self.snapshots = snapshots if snapshots is not None else {}  # learner -> rule -> parameters when it fired

    @property
    def active(self) -> list[int]:
        return [i for g in self.groups for i in g.active]

    @classmethod
    def start(cls, specs: list[Spec], params: TrainParams) -> "Batch":
        learners = [Learner(s, Streams.for_seed(s), c) for s, c in specs]
        rows = np.stack([initial_row(l.streams.init_seed) for l in learners]).astype(params.dtype)
        members: dict[tuple[str, float], list[int]] = {}
        for i, l in enumerate(learners):
            members.setdefault((l.choices.optimizer, l.choices.lr), []).append(i)
        groups = [Group.start(opt, lr, rows[idx], idx, params.backend) for (opt, lr), idx in members.items()]
        return cls(learners, rows, groups, 0)

    @classmethod
    def restore(cls, state: dict, specs: list[Spec], params: TrainParams) -> "Batch":
        learners = [Learner(s, Streams.for_seed(s), c) for s, c in specs]
        for l, st, steps in zip(learners, state["learners"], unpack_curves(state["curves"])):
            l.steps, l.stopped = steps.tolist(), st["stopped"]
            l.rules = RuleState(**st["rules"])
            l.streams.restore(st["streams"])
        groups = [Group.restore(g, params.backend) for g in state["groups"]]
        return cls(learners, np.array(state["final_rows"]), groups, state["episode"], unpack_snapshots(state["snapshots"]))

    def state(self) -> dict:
        owners = sorted(self.snapshots)
        return {
            "episode": self.episode,
            "final_rows": self.final_rows,
            "groups": [g.state() for g in self.groups],
            "learners": [{"rules": l.rules.state(), "stopped": l.stopped, "streams": l.streams.state()} for l in self.learners],
            "curves": pack_curves([l.steps for l in self.learners]),
            "snapshots": pack_snapshots(owners, [self.snapshots[o] for o in owners], self.final_rows.dtype),
        }

    def learning(self, params: TrainParams) -> bool:
        return bool(self.active) and self.episode < params.max_episodes

    def play_and_learn(self, params: TrainParams) -> None:
        """Algorithm 2's loop body for every active learner: play one episode, update once."""
        active = self.active
        batch = [self.learners[i] for i in active]
        rows = self.groups[0].param if len(self.groups) == 1 else np.concatenate([g.param for g in self.groups])
        ep = rollout(rows, [l.streams for l in batch], params.dropout, np.dtype(params.dtype))
        returns = batch_returns(ep.mask, [l.choices for l in batch])
        before = rows.copy()  # the last finite parameters, should this step diverge
        grad = compute_gradient(params.backend, rows, ep, returns)
        start = 0
        for g in self.groups:
            g.step(grad[start : start + len(g.active)])
            start += len(g.active)
        self.episode += 1
        after = self.groups[0].param if len(self.groups) == 1 else np.concatenate([g.param for g in self.groups])
        # A learner whose update left a non-finite parameter has diverged: it can learn no
        # more, and it keeps the parameters it played its last episode with. The test is
        # per row, so the other learners go on exactly as they would have alone.
        diverged = (~np.isfinite(after).all(axis=1)).tolist()
        snapshot = params.stop in SNAPSHOT_STOPS
        for j, (i, l, length, bad) in enumerate(zip(active, batch, ep.lengths.tolist(), diverged)):
            fired = l.record(int(length), params.stop)
            if bad:
                l.stopped = "diverged"
            elif l.stopped is None and self.episode >= params.max_episodes:
                l.stopped = "max_episodes"
            if snapshot and fired:
                row = (before if bad else after)[j].copy()
                self.snapshots.setdefault(i, {}).update({r: row for r in fired})
            if l.stopped is not None:
                self.final_rows[i] = (before if bad else after)[j]
        self._compact()

    def _compact(self) -> None:
        """Stopped learners leave their groups, and empty groups the batch."""
        for g in self.groups:
            keep = [j for j, i in enumerate(g.active) if self.learners[i].stopped is None]
            if len(keep) < len(g.active):
                g.compact(keep)
        self.groups = [g for g in self.groups if g.active]

    def advance(self, params: TrainParams) -> None:
        """Algorithm 2's loop body for the active learners: one episode and update each, or,
        with the compiled backend (dropout 0), a block of them in one compiled call
        (`learn_block`), up to the next checkpoint and the episode budget. The block gives
        the bits of episode-by-episode steps; it only leaves Python less often."""
        if params.backend != "compiled" or params.dropout > 0:
            self.play_and_learn(params)
            return
        to_checkpoint = params.checkpoint_every - self.episode % params.checkpoint_every
        block = min(BLOCK_EPISODES, max(1, BLOCK_LEARNER_EPISODES // len(self.active)), to_checkpoint,
                    params.max_episodes - self.episode)
        self.learn_block(params, block)

    def learn_block(self, params: TrainParams, block: int) -> None:
        """`block` episodes (fewer for a learner that stops) of every active learner by
        compiled.learn_block; then the book-keeping `play_and_learn` does per episode."""
        active = self.active
        batch = [self.learners[i] for i in active]
        n, dt = len(active), np.dtype(params.dtype)
        rows = np.ascontiguousarray(np.concatenate([g.param for g in self.groups]))
        exp_avg = np.ascontiguousarray(np.concatenate([g.compiled_opt.exp_avg for g in self.groups]))
        exp_avg_sq = np.ascontiguousarray(np.concatenate([g.compiled_opt.exp_avg_sq for g in self.groups]))
        group = np.repeat(np.arange(len(self.groups)), [len(g.active) for g in self.groups])
        kind = np.array([0 if g.optimizer == "adam" else 1 for g in self.groups], dtype=np.int64)
        scalars = np.stack([g.compiled_opt.scalars(block, dt) for g in self.groups])
        # the streams' draws for the block, as `rollout` draws them episode by episode
        states = [(l.streams.env.bit_generator.state, l.streams.actions.bit_generator.state) for l in batch]
        state0 = np.stack([l.streams.env.uniform(low=-0.05, high=0.05, size=(block, 4)) for l in batch])
        uniforms = np.stack([l.streams.actions.random((block, MAX_STEPS)) for l in batch])
        ring = np.zeros((n, GYM_WINDOW), dtype=np.int64)
        for j, l in enumerate(batch):  # episode e's length at e % GYM_WINDOW
            last = l.steps[-GYM_WINDOW:]
            ring[j, np.arange(len(l.steps) - len(last), len(l.steps)) % GYM_WINDOW] = last
        count = np.array([len(l.steps) for l in batch], dtype=np.int64)
        running = np.array([[l.rules.running, l.rules.running_2017] for l in batch], dtype=np.float64)
        counters = np.array([[l.rules.window, l.rules.perfect_run] for l in batch], dtype=np.int64)
        fired = np.array([[l.rules.fired.get(r, 0) for r in STOP_RULES] for l in batch], dtype=np.int64)
        stop = STOP_RULES.index(params.stop) if params.stop in STOP_RULES else {"all": compiled.STOP_ALL, "none": compiled.STOP_NONE}[params.stop]
        lengths, played = np.zeros((n, block), dtype=np.int64), np.zeros(n, dtype=np.int64)
        stopped, final = np.zeros(n, dtype=np.int64), np.zeros_like(rows)
        snapshot = params.stop in SNAPSHOT_STOPS
        snaps = np.zeros((n if snapshot else 0, compiled.N_RULES, rows.shape[1]), dtype=rows.dtype)
        snapped = np.zeros((n, compiled.N_RULES), dtype=np.bool_)
        compiled.learn_block(
            rows, exp_avg, exp_avg_sq, group, kind, scalars,
            np.array([l.choices.gamma for l in batch], dtype=np.float64),
            np.array([l.choices.normalize_returns for l in batch], dtype=np.bool_),
            np.array([l.choices.discount_weights for l in batch], dtype=np.bool_), EPS,
            state0, uniforms, ring, count, running, counters, fired, stop, params.max_episodes,
            lengths, played, stopped, final, snaps, snapped)  # fmt: skip
        self.episode += int(played.max())
        names = {compiled.STOP_ALL: "all", compiled.STOPPED_MAX: "max_episodes", compiled.STOPPED_DIVERGED: "diverged"}
        for j, (i, l) in enumerate(zip(active, batch)):
            k = int(played[j])
            old = dict(l.rules.fired)
            l.steps.extend(lengths[j, :k].tolist())
            l.rules.running, l.rules.running_2017 = float(running[j, 0]), float(running[j, 1])
            l.rules.window, l.rules.perfect_run = int(counters[j, 0]), int(counters[j, 1])
            new = sorted((int(fired[j, r]), r) for r in range(compiled.N_RULES) if fired[j, r] and STOP_RULES[r] not in old)
            for episode, r in new:  # in the order they fired, as RuleState.update adds them
                l.rules.fired[STOP_RULES[r]] = episode
                if snapped[j, r]:
                    self.snapshots.setdefault(i, {})[STOP_RULES[r]] = snaps[j, r].copy()
            code = int(stopped[j])
            if code != compiled.ACTIVE:
                l.stopped = STOP_RULES[code] if code < compiled.N_RULES else names[code]
                self.final_rows[i] = final[j]
                if k < block:  # it drew episodes it never played: its streams as after episode k
                    l.streams.env.bit_generator.state, l.streams.actions.bit_generator.state = states[j]
                    l.streams.env.uniform(low=-0.05, high=0.05, size=(k, 4))
                    l.streams.actions.random((k, MAX_STEPS))
        start = 0
        for g in self.groups:
            end = start + len(g.active)
            g.param[:] = rows[start:end]
            g.compiled_opt.exp_avg[:], g.compiled_opt.exp_avg_sq[:] = exp_avg[start:end], exp_avg_sq[start:end]
            if g.optimizer == "adam":
                g.compiled_opt.step_count += block
            start = end
        self._compact()

    def finished(self, offset: int = 0) -> list[Finished]:
        """Every learner, as Finished; `offset`: the index of this batch's first learner in its run."""
        return [
            Finished(offset + i, l.seed, np.asarray(l.steps, dtype=np.int16), cast(str, l.stopped), l.running, self.final_rows[i],
                     dict(l.rules.fired), self.snapshots.get(i, {}))
            for i, l in enumerate(self.learners)
        ]


def warm_kernels(params: TrainParams) -> None:
    """Load (compile, on a cold cache) the compiled backend's kernels for `params`' dtype
    in this process: forked workers then inherit them, where each would load or compile
    its own."""
    if params.backend != "compiled" or params.dropout > 0:
        return
    one = params.model_copy(update={"max_episodes": 1, "stop": "none"})
    Batch.start([(0, Choices.of(1.0, one))], one).learn_block(one, 1)
