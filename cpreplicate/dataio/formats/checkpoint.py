"""torch.save-format files: the checks every policy.pt and checkpoint passes before it is
unpickled, and the structure of a training checkpoint's payload (checkpoints.write_checkpoint).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from cpreplicate.dataio.config import STOP_RULES
from cpreplicate.dataio.formats.core import STEPS_RANGE, STOPPED
from cpreplicate.dataio.formats.runs import rule_state_of
from cpreplicate.errors import BadInput
from cpreplicate.task.cartpole import MAX_STEPS


# --- torch files: policies and checkpoints ---------------------------------------------
# torch.load(weights_only=True) runs no code, but it allocates what the file claims: a zip
# entry deflated from 1 GiB to 1 MB, a storage of 1 GiB behind a (128, 4) view, a tensor on
# the meta device (no data at all). These checks, shared by every reader of a torch file
# (policy.load_policy; checkpoints, read by torchfile.loads, which admits only exact dense
# CPU tensors, through check_checkpoint), refuse them in one line.

MAX_POLICY_BYTES = 1 << 20  # a 4-128-2 policy is about 4 KB (float32) or 8 KB (float64)
_MAX_ZIP_ENTRIES = 100_000


def check_torch_zip(data: bytes, where: Path | str) -> None:
    """`data` must be torch.save's zip archive with every entry stored (torch.save never
    compresses), so nothing in it unpacks to more than the file's own size; BadInput
    otherwise. The legacy (pre-zip) format is refused: it allocates storages of the sizes
    it claims before reading them."""
    import io
    import zipfile

    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            entries = z.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError) as exc:
        raise BadInput(f"{where}: not a torch.save zip archive ({exc.__class__.__name__})") from exc
    if len(entries) > _MAX_ZIP_ENTRIES:
        raise BadInput(f"{where}: {len(entries)} entries in its archive; not torch.save's")
    packed = [e for e in entries if e.compress_type != zipfile.ZIP_STORED]
    if packed:
        raise BadInput(f"{where}: entry {packed[0].filename[:60]!r} is compressed; torch.save stores every entry as it is")
    total = sum(e.file_size for e in entries)
    if total > len(data):
        raise BadInput(f"{where}: its entries claim {total} bytes in a {len(data)}-byte file")


def check_tensor(t: Any, where: str) -> None:
    """A tensor as our writers save it: dense (strided), on the CPU (not the meta device),
    contiguous, and exactly the size of its storage (no 1 GiB storage behind a small view).
    BadInput naming `where` otherwise."""
    import torch

    if not isinstance(t, torch.Tensor):
        raise BadInput(f"{where}: a {type(t).__name__}, expected a tensor")
    if t.layout != torch.strided or t.is_quantized:
        raise BadInput(f"{where}: a {t.layout} tensor; expected a dense one")
    if t.device.type != "cpu":
        raise BadInput(f"{where}: a tensor on the {t.device.type} device; expected a CPU tensor with its data")
    if t.is_conj() or t.is_neg() or t.requires_grad:
        raise BadInput(f"{where}: a tensor with lazy conj/neg or autograd state; expected plain data")
    need = t.numel() * t.element_size()
    held = t.untyped_storage().nbytes()
    if held != need or t.storage_offset() != 0 or not t.is_contiguous():
        raise BadInput(f"{where}: a {tuple(t.shape)} {t.dtype} tensor ({need} bytes) stored in {held} bytes"
                       f"{'' if t.is_contiguous() else ', not contiguous'}; expected exactly its own data")


def load_torch(data: bytes, where: Path | str, max_depth: int = 64) -> Any:
    """torch.load(weights_only=True) of bytes that passed `check_torch_zip`, every tensor in
    the result through `check_tensor` and its nesting at most `max_depth` deep. BadInput
    (one line naming `where`) for anything else, whatever torch raises."""
    import io

    import torch

    check_torch_zip(data, where)
    try:
        obj = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # the safe unpickler's refusals; its advice to unpickle unsafely is not repeated
        raise BadInput(f"{where}: not plain torch data ({exc.__class__.__name__})") from exc
    check_plain(obj, str(where), max_depth)
    return obj


def check_plain(obj: Any, where: str, max_depth: int = 64) -> None:
    """Plain data as our torch files hold it: dicts (string or integer keys), lists,
    tuples, numbers, strings, None and arrays, nested at most `max_depth` deep. Arrays are
    numpy's, as torchfile.loads returns them (each exactly its own data), or, read by
    torch.load, `check_tensor` tensors (torch dtypes allowed beside them). Iterative: a deep
    structure is an error, never a RecursionError."""
    torch = sys.modules.get("torch")  # tensors can only be here if torch is loaded: never import it
    tensor, dtype = (torch.Tensor, (torch.dtype,)) if torch is not None else ((), ())
    todo: list[tuple[Any, str, int]] = [(obj, where, 0)]
    while todo:
        x, at, depth = todo.pop()
        if depth > max_depth:
            raise BadInput(f"{at}: nested deeper than {max_depth} levels")
        if type(x) is np.ndarray:
            continue
        if isinstance(x, tensor):
            check_tensor(x, at)
        elif isinstance(x, dict):
            for k, v in x.items():
                if not isinstance(k, (str, int)) or isinstance(k, bool):
                    raise BadInput(f"{at}: a key of type {type(k).__name__}; expected strings or integers")
                todo.append((v, f"{at}.{str(k)[:40]}", depth + 1))
        elif isinstance(x, (list, tuple)):
            todo.extend((v, f"{at}[{i}]", depth + 1) for i, v in enumerate(x))
        elif not (x is None or isinstance(x, (bool, int, float, str, *dtype))):
            raise BadInput(f"{at}: a {type(x).__name__}; expected plain data")


# --- training checkpoints (checkpoints.write_checkpoint's payload) ------------------------
# A checkpoint whose SHA-256 is valid can still hold the wrong structure (written by other
# code, or crafted): resuming it raised TypeError or RuntimeError, or trained on meta
# tensors and wrote policies without data. checkpoints.parse_checkpoint calls
# check_checkpoint on what torchfile.loads returned (tensors as numpy arrays), so such a
# file is one "corrupt" line.
# The structure is RunJob.save's and RunJob.shard_blob's, with Batch.state's batch: keep
# _check_batch in step with batch.Batch / Group.

_PCG_KEYS = {"bit_generator", "state", "has_uint32", "uinteger"}


class _Bad(Exception):
    """A structural problem, as its message; check_checkpoint turns it into BadInput."""


def _need(ok: bool, what: str) -> None:
    if not ok:
        raise _Bad(what)


def _int(x: Any, where: str, lo: int = 0) -> int:
    _need(isinstance(x, int) and not isinstance(x, bool) and x >= lo, f"{where} is not an integer >= {lo}")
    return x


def _ints(x: Any, where: str, lo: int = 0) -> list[int]:
    _need(isinstance(x, list), f"{where} is not a list")
    return [_int(v, f"{where}[{i}]", lo) for i, v in enumerate(x)]


def _dict(x: Any, where: str, keys: set[str] | None = None) -> dict:
    _need(isinstance(x, dict), f"{where} is not a mapping")
    if keys is not None:
        _need(keys <= x.keys(), f"{where} lacks {', '.join(sorted(keys - x.keys()))}")
    return x


def _no_tensors(x: Any, where: str) -> None:
    """Values the caller compares with == (a run's config, a shard's learners): no tensor
    (array), whose truth value would raise instead of comparing."""
    todo = [x]
    while todo:
        v = todo.pop()
        _need(not isinstance(v, np.ndarray), f"{where} holds a tensor")
        todo.extend(v.values() if isinstance(v, dict) else v if isinstance(v, (list, tuple)) else ())


def _tensor(x: Any, where: str, ndim: int, dtypes: tuple[str, ...]) -> Any:
    """A tensor of the file, as torchfile.loads returns it: a numpy array."""
    _need(isinstance(x, np.ndarray) and x.ndim == ndim and x.dtype.name in dtypes,
          f"{where} is not a {ndim}-d {' or '.join(dtypes)} tensor")
    return x


def _rows(x: Any, where: str, n: int | None, width: list[int]) -> Any:
    t = _tensor(x, where, 2, ("float32", "float64"))
    _need(n is None or t.shape[0] == n, f"{where} has {t.shape[0]} rows, expected {n}")
    if not width:
        width.append(t.shape[1])
    _need(t.shape[1] == width[0], f"{where} rows are {t.shape[1]} wide, the others {width[0]}")
    return t


def _check_curves_blob(c: Any, where: str, n: int) -> None:
    _dict(c, where, {"lengths", "steps"})
    lengths = _tensor(c["lengths"], f"{where}.lengths", 1, ("int64",))
    steps = _tensor(c["steps"], f"{where}.steps", 1, ("int16",))
    _need(lengths.shape[0] == n, f"{where}.lengths has {lengths.shape[0]} entries for {n} learners")
    _need(bool((lengths >= 0).all()) and int(lengths.sum()) == steps.shape[0], f"{where}: lengths do not add up to steps")
    _need(bool(((steps >= STEPS_RANGE[0]) & (steps <= STEPS_RANGE[1])).all()), f"{where}.steps outside 1..{MAX_STEPS}")


def _curves_of(c: dict) -> list[np.ndarray]:
    ends = np.cumsum(c["lengths"])
    steps = c["steps"]
    return [steps[e - n : e] for e, n in zip(ends.tolist(), c["lengths"].tolist())]


def _check_rules(rules: dict, curve: np.ndarray, where: str) -> None:
    """A learner's stop-rule state must be its curve's (rule_state_of): otherwise a resumed
    run would report rules firing that its curves.csv does not show."""
    want = rule_state_of(curve)
    for k, v in want.items():
        _need(rules.get(k) == v, f"{where}.{k} is not what the learner's {len(curve)} episodes give")


def _check_snapshots(sn: Any, where: str, owners: set[int], width: list[int]) -> None:
    _dict(sn, where, {"owner", "rule", "rows"})
    own = _ints(sn["owner"], f"{where}.owner")
    _need(isinstance(sn["rule"], list) and all(r in STOP_RULES for r in sn["rule"]) and len(sn["rule"]) == len(own),
          f"{where}.rule is not one stop rule per owner")
    _need(set(own) <= owners, f"{where}.owner names a learner that is not there")
    _rows(sn["rows"], f"{where}.rows", len(own), width)


def _optimizer_group(name: str, lr: float) -> dict:
    """The param group update.make_optimizer's optimizer saves (keep in step with it):
    load_state_dict adopts the saved group's hyperparameters, so they must be these."""
    import torch

    make = {"adam": torch.optim.Adam, "sgd": torch.optim.SGD}[name]
    return make([torch.zeros(1)], lr=lr, fused=True).state_dict()["param_groups"][0]


def _check_compiled_optimizer(st: Any, where: str, param: Any) -> None:
    """compiled.Optimizer.state(): its step count and Adam's moments, each of the parameter
    matrix's shape and dtype (the second moment never negative)."""
    _dict(st, where, {"step", "exp_avg", "exp_avg_sq"})
    _int(st["step"], f"{where}.step")
    for k in ("exp_avg", "exp_avg_sq"):
        v = _tensor(st[k], f"{where}.{k}", 2, ("float32", "float64"))
        _need(tuple(v.shape) == tuple(param.shape) and v.dtype == param.dtype, f"{where}.{k} is not of the parameter's shape")
    _need(bool((st["exp_avg_sq"] >= 0).all()), f"{where}.exp_avg_sq is negative")


def _check_optimizer(st: Any, where: str, param: Any, name: str, lr: float, backend: str) -> None:
    if backend == "compiled":
        return _check_compiled_optimizer(st, where, param)
    _dict(st, where, {"state", "param_groups"})
    groups = st["param_groups"]
    _need(isinstance(groups, list) and len(groups) == 1 and isinstance(groups[0], dict)
          and groups[0].get("params") == [0], f"{where}.param_groups is not one group of one parameter")
    _no_tensors(groups, f"{where}.param_groups")
    _need(groups[0] == _optimizer_group(name, lr), f"{where}.param_groups holds other hyperparameters than {name}'s")
    state = _dict(st["state"], f"{where}.state")
    _need(set(state) <= {0}, f"{where}.state is not of parameter 0")
    for name, v in _dict(state.get(0, {}), f"{where}.state.0").items():
        _need(v is None or isinstance(v, np.ndarray) and v.dtype.kind == "f"
              and (v.ndim == 0 or tuple(v.shape) == tuple(param.shape)), f"{where}.state.0.{name} is not of the parameter's shape")


def _check_streams(st: Any, where: str) -> None:
    _dict(st, where, {"init_seed", "env", "actions", "dropout"})
    _int(st["init_seed"], f"{where}.init_seed")
    for name in ("env", "actions", "dropout"):
        g = _dict(st[name], f"{where}.{name}", _PCG_KEYS)
        inner = _dict(g["state"], f"{where}.{name}.state", {"state", "inc"})
        _need(g["bit_generator"] == "PCG64", f"{where}.{name} is not a PCG64 state")
        for k in ("state", "inc"):
            _int(inner[k], f"{where}.{name}.state.{k}")
        _int(g["has_uint32"], f"{where}.{name}.has_uint32"), _int(g["uinteger"], f"{where}.{name}.uinteger")


def _check_batch(b: Any, where: str, width: list[int], backend: str) -> None:
    """batch.Batch.state(): what Batch.restore reads (its optimizer states are the
    `backend`'s: compiled.Optimizer's or torch.optim's)."""
    _dict(b, where, {"episode", "final_rows", "groups", "learners", "curves", "snapshots"})
    _int(b["episode"], f"{where}.episode")
    _need(isinstance(b["learners"], list), f"{where}.learners is not a list")
    n = len(b["learners"])
    _rows(b["final_rows"], f"{where}.final_rows", n, width)
    _need(isinstance(b["groups"], list), f"{where}.groups is not a list")
    seen: list[int] = []
    for i, g in enumerate(b["groups"]):
        at = f"{where}.groups[{i}]"
        _dict(g, at, {"optimizer", "lr", "active", "param", "state"})
        _need(g["optimizer"] in ("adam", "sgd"), f"{at}.optimizer is not adam or sgd")
        _need(isinstance(g["lr"], float) and math.isfinite(g["lr"]) and g["lr"] > 0, f"{at}.lr is not a step > 0")
        active = _ints(g["active"], f"{at}.active")
        seen += active
        _check_optimizer(g["state"], f"{at}.state", _rows(g["param"], f"{at}.param", len(active), width),
                         g["optimizer"], g["lr"], backend)
    _need(len(set(seen)) == len(seen) and set(seen) <= set(range(n)), f"{where}.groups: active learners repeat or are unknown")
    for i, l in enumerate(b["learners"]):
        at = f"{where}.learners[{i}]"
        _dict(l, at, {"rules", "stopped", "streams"})
        r = _dict(l["rules"], f"{at}.rules", {"running", "running_2017", "window", "perfect_run", "fired"})
        _need(all(isinstance(r[k], float) and math.isfinite(r[k]) for k in ("running", "running_2017")),
              f"{at}.rules: running rewards are not finite floats")
        _int(r["window"], f"{at}.rules.window"), _int(r["perfect_run"], f"{at}.rules.perfect_run")
        fired = _dict(r["fired"], f"{at}.rules.fired")
        _need(set(fired) <= set(STOP_RULES), f"{at}.rules.fired names an unknown rule")
        [_int(v, f"{at}.rules.fired.{k}", 1) for k, v in fired.items()]
        _need(l["stopped"] is None or l["stopped"] in STOPPED, f"{at}.stopped is not a stop")
        _check_streams(l["streams"], f"{at}.streams")
    _check_curves_blob(b["curves"], f"{where}.curves", n)
    for i, (l, curve) in enumerate(zip(b["learners"], _curves_of(b["curves"]))):
        _need(len(curve) <= b["episode"], f"{where}.learners[{i}] played more episodes than the batch")
        _check_rules(l["rules"], curve, f"{where}.learners[{i}].rules")
    _check_snapshots(b["snapshots"], f"{where}.snapshots", set(range(n)), width)


def _check_finished(f: Any, where: str, width: list[int]) -> None:
    """batch.pack_finished(): what _unpack_finished reads."""
    _dict(f, where, {"index", "seeds", "stopped", "running", "fired", "rows", "snapshots", "lengths", "steps"})
    index = _ints(f["index"], f"{where}.index")
    m = len(index)
    _need(len(_ints(f["seeds"], f"{where}.seeds")) == m, f"{where}.seeds: not one per learner")
    _need(isinstance(f["stopped"], list) and len(f["stopped"]) == m and all(s in STOPPED for s in f["stopped"]),
          f"{where}.stopped: not one stop per learner")
    _need(isinstance(f["running"], list) and len(f["running"]) == m
          and all(isinstance(v, float) and math.isfinite(v) for v in f["running"]), f"{where}.running: not one float per learner")
    _need(isinstance(f["fired"], list) and len(f["fired"]) == m and all(isinstance(d, dict) and set(d) <= set(STOP_RULES)
          and all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in d.values()) for d in f["fired"]),
          f"{where}.fired: not one rule -> episode mapping per learner")
    _need(len(set(index)) == m, f"{where}.index repeats a learner")
    _rows(f["rows"], f"{where}.rows", m, width)
    _check_snapshots(f["snapshots"], f"{where}.snapshots", set(index), width)
    _check_curves_blob({"lengths": f["lengths"], "steps": f["steps"]}, where, m)
    for i, curve in enumerate(_curves_of(f)):
        want = rule_state_of(curve)
        _need(f["fired"][i] == want["fired"] and f["running"][i] == want["running"],
              f"{where}: learner {index[i]}'s rules are not what its {len(curve)} episodes give")


def _backend_of(config: dict) -> str:
    """The train backend a checkpoint's config names (a train_many job's: its first run's;
    they agree), which says whose optimizer state its batch holds."""
    runs = config.get("runs")
    first = runs[0] if isinstance(runs, list) and runs and isinstance(runs[0], dict) else config
    backend = first.get("backend", "torch")
    _need(backend in ("compiled", "torch", "numpy"), "config names no known backend")
    return backend


def check_checkpoint(blob: Any, keys: set[str]) -> None:
    """The structure of a training checkpoint's payload (a run's: config, plan, chunk,
    finished, batch; a shard's: config, shard, learners, batch) as torchfile.loads returns
    it, tensors as numpy arrays; BadInput naming the first problem. What the checkpoint is
    *of* (its config against the run's) is the caller's to compare."""
    try:
        check_plain(blob, "payload")
    except BadInput as exc:
        raise BadInput(f"unexpected contents: {exc}") from None
    try:
        _dict(blob, "payload", keys)
        _dict(blob["config"], "config")
        _no_tensors(blob["config"], "config")
        width: list[int] = []
        if "plan" in blob:
            plan = _ints(blob["plan"], "plan", 1)
            _need(0 <= _int(blob["chunk"], "chunk") <= len(plan), "chunk is not one of the plan's")
            _check_finished(blob["finished"], "finished", width)
        if "shard" in blob:
            _int(blob["shard"], "shard")
            _need(isinstance(blob["learners"], list), "learners is not a list")
            _no_tensors(blob["learners"], "learners")
        if blob["batch"] is not None:
            _check_batch(blob["batch"], "batch", width, _backend_of(blob["config"]))
    except _Bad as exc:
        raise BadInput(f"unexpected contents: {exc}") from None
