"""Checkpoints of a run and of its shards: where they live, their bytes (a header, a SHA-256
and torch.save's format of plain data, cpreplicate.dataio.torchfile), and the checks a
checkpoint passes before a run resumes from it.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import re
from pathlib import Path

import numpy as np

from cpreplicate.dataio import formats, torchfile
from cpreplicate.dataio.config import TrainParams
from cpreplicate.dataio.files import check_own_dir, read_regular, real_dir, remove_leftovers, write_bytes_atomic
from cpreplicate.errors import BadInput


def checkpoint_path(out: Path) -> Path:
    """Next to, not inside, the output directory: `dvc repro` deletes a stage's outputs
    before running it, and the checkpoint must survive that to resume."""
    return out.parent / f".{out.name}.ckpt"


def shard_dir(out: Path) -> Path:
    """Beside the run's checkpoint: the checkpoints of the shards that worker processes or
    Ray tasks train (`shard-K.ckpt`, one per shard K of the run's plan). The name ends in
    .ckpt, so the same .dvcignore/.gitignore pattern hides it."""
    return out.parent / f".{out.name}.shards.ckpt"


def shard_path(sdir: Path, k: int) -> Path:
    return sdir / f"shard-{k}.ckpt"


def config_key(gamma: float, seeds: list[int], p: TrainParams) -> dict:
    # where a run executes (executor, workers) and how often it saves never change a
    # result: a run resumed under another executor or worker count is the same run
    cfg = p.model_dump(exclude={"gammas", "seeds", "threads", "checkpoint_every", "executor", "workers"})
    return {"gamma": gamma, "seeds": list(seeds), **cfg}


# The file is this line, the SHA-256 (hex) of the payload and a newline, then the payload:
# torch.save's format of plain data (arrays as tensors, dicts, lists, numbers, strings,
# None), written and read by cpreplicate.dataio.torchfile without torch (and readable by
# torch.load(weights_only=True)); reading runs no code the file could name.
CHECKPOINT_MAGIC = b"cpreplicate checkpoint 2\n"


CHECKPOINT_KEYS = {"config", "plan", "chunk", "finished", "batch"}
SHARD_KEYS = {"config", "shard", "learners", "batch"}  # a shard checkpoint (shard_path)


def checkpoint_bytes(blob: dict) -> bytes:
    """The checkpoint file's bytes for `blob` (plain data and numpy arrays): header,
    checksum, torch.save-format payload."""
    payload = torchfile.dumps(blob)
    return CHECKPOINT_MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload


def write_checkpoint(path: Path, blob: dict) -> None:
    write_bytes_atomic(path, checkpoint_bytes(blob))


def corrupt(path: Path, reason: str) -> BadInput:
    return BadInput(f"checkpoint {path} is corrupt ({reason}); rerun with --fresh to discard it and start over")


# The largest checkpoint read: far above any run's (a learner's state and curve are tens of
# KB), far below what would exhaust the memory of the machine reading it.
CHECKPOINT_LIMIT = 4 << 30


def read_checkpoint(path: Path, keys: set[str] = CHECKPOINT_KEYS) -> dict:
    """The blob `write_checkpoint` saved; BadInput (one line, naming the file) if the file
    is not exactly that: a flipped bit or a cut-off file must not resume into another run.
    Only a regular file is read, never through a symlink, at most CHECKPOINT_LIMIT bytes
    (files.read_regular)."""
    try:
        data = read_regular(path, CHECKPOINT_LIMIT)
    except OSError as exc:
        raise corrupt(path, f"unreadable: {exc.strerror}") from exc
    return parse_checkpoint(path, data, keys)


def read_shard_bytes(path: Path) -> bytes | None:
    """A shard checkpoint's bytes for a worker to parse, or None if there is none; read as
    read_checkpoint reads (a regular file, no symlink, bounded), BadInput otherwise."""
    if not os.path.lexists(path):
        return None
    try:
        return read_regular(path, CHECKPOINT_LIMIT)
    except OSError as exc:
        raise corrupt(path, f"unreadable: {exc.strerror}") from exc


def parse_checkpoint(path: Path, data: bytes, keys: set[str] = CHECKPOINT_KEYS) -> dict:
    """`read_checkpoint` of bytes already read (`path` names them in messages)."""
    bad = functools.partial(corrupt, path)
    start = len(CHECKPOINT_MAGIC) + 65  # magic, 64 hex digits, newline
    if not data:
        raise bad("empty file")
    if not data.startswith(CHECKPOINT_MAGIC):
        raise bad("truncated header" if CHECKPOINT_MAGIC.startswith(data) else "not a cpreplicate checkpoint")
    if len(data) < start or data[start - 1 : start] != b"\n":
        raise bad("truncated header")
    payload = data[start:]
    if hashlib.sha256(payload).hexdigest().encode() != data[len(CHECKPOINT_MAGIC) : start - 1]:
        raise bad("checksum mismatch: truncated or altered")
    try:
        formats.check_torch_zip(payload, "payload")  # nothing in it unpacks to more than the file holds
        blob = torchfile.loads(payload)  # plain data and arrays only: no code, no torch
        formats.check_checkpoint(blob, keys)  # a valid SHA over the wrong structure, bombs
    except BadInput as exc:
        raise bad(str(exc)) from exc
    except Exception as exc:  # whatever the restricted unpickler refuses, in one line
        raise bad(f"not plain data: {type(exc).__name__}: {' '.join(str(exc).split())[:120]}") from exc
    return blob


def resumable_checkpoint(ckpt: Path, key: dict, resume: bool, fresh: bool, n_learners: int) -> dict | None:
    """The checkpoint to resume from, or None to start over. A checkpoint is an
    interrupted run's only copy, so one that cannot be resumed stops the run (BadInput)
    rather than being overwritten, unless `fresh` says to discard it."""
    if fresh or not (ckpt.exists() or ckpt.is_symlink()):
        return None
    if not resume:
        raise BadInput(
            f"resuming was declined but a checkpoint exists at {ckpt}; resume it (drop --no-resume), "
            "or delete it / pass --fresh to start over"
        )
    saved = read_checkpoint(ckpt)
    if saved["config"] != key:
        raise BadInput(
            f"a checkpoint of another configuration exists at {ckpt}; resume with the same settings, "
            "or delete it / pass --fresh to start over"
        )
    if sum(saved["plan"]) != n_learners or not 0 <= saved["chunk"] <= len(saved["plan"]):
        raise corrupt(ckpt, "its seed batches do not match its seeds")
    return saved


def remove_checkpoint_leftovers(ckpt: Path, sdir: Path) -> None:
    """A killed run's temporaries of its checkpoint writes (`..NAME.ckpt.XXXXXXXX.tmp`,
    `.shard-K.ckpt.XXXXXXXX.tmp` in the shard directory); only those names, only in a real
    shard directory (BadInput for a symlink there). Called holding the output's lock."""
    check_own_dir(sdir, "the shard checkpoint directory")
    remove_leftovers(ckpt.parent, re.escape(ckpt.name))
    remove_leftovers(sdir, r"shard-[0-9]+\.ckpt")


def check_shard_dir(sdir: Path, ckpt: Path, saved: dict | None, fresh: bool) -> None:
    """Shard checkpoints belong to the run checkpoint beside them: without it they are
    another run's leftovers, which are neither resumed nor deleted unasked."""
    check_own_dir(sdir, "the shard checkpoint directory")
    if saved is None and not fresh and (sdir.exists() or sdir.is_symlink()):
        raise BadInput(
            f"shard checkpoints of an interrupted run exist at {sdir} without its checkpoint {ckpt}; "
            "delete them or pass --fresh to start over"
        )


def shard_states(sdir: Path, key: dict, plan: list[int], learners: list[list]) -> dict[int, dict]:
    """The saved batch state of every shard that has a checkpoint in `sdir`, by shard index;
    BadInput (corrupt) for a file that is not exactly one of this run's shards."""
    check_own_dir(sdir, "the shard checkpoint directory")
    if not sdir.is_dir():
        return {}
    bounds = np.cumsum([0, *plan]).tolist()
    states = {}
    for path in sorted(sdir.glob("shard-*.ckpt")):
        blob = read_checkpoint(path, SHARD_KEYS)
        k = blob["shard"]
        if blob["config"] != key or not isinstance(k, int) or not 0 <= k < len(plan) or path != shard_path(sdir, k) \
                or blob["learners"] != learners[bounds[k] : bounds[k + 1]]:
            raise corrupt(path, "it is not a shard of the run checkpoint beside it")
        states[k] = blob["batch"]
    return states


def newest_state(*states: dict | None) -> dict | None:
    """Of saved states of one shard (the same deterministic run at different episodes),
    the one furthest along."""
    found = [s for s in states if s is not None]
    return max(found, key=lambda s: s["episode"]) if found else None


def remove_shards(sdir: Path) -> None:
    """Delete a run's shard checkpoints (and temporaries of their writes), then the directory;
    only in a real directory: through a symlink planted there it would delete another
    directory's shard-* files (the run refused it before any work: checkpoints.check_shard_dir)."""
    if not real_dir(sdir):
        return
    for path in sdir.iterdir():
        if path.name.startswith(("shard-", ".shard-")):
            path.unlink(missing_ok=True)
    with contextlib.suppress(OSError):  # someone else's file in it: leave the directory
        sdir.rmdir()
