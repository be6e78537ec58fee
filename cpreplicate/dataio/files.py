"""Atomic, deterministic file output shared by every stage, and the checks that find an
unusable output path before any work is done.

Every file is written to a temporary sibling and renamed into place, so an interrupted run
never leaves a truncated file behind; a set of files that belongs together (a training
run's directory) is staged in a temporary sibling directory and renamed into place whole.
Files and directories get the permissions the umask allows (results are for reading), not
the 0600/0700 of `tempfile`. JSON is written with sorted keys and a trailing newline so
the same data always gives the same bytes.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import errno
import fcntl
import io
import json
import os
import re
import shutil
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

from cpreplicate.errors import BadInput

# Temporary siblings add a prefix and suffix to a name (".NAME.<random>.tmp", ".NAME.ckpt");
# a name must leave this much room below the file system's limit.
NAME_MARGIN = 24


def default_mode(directory: bool = False) -> int:
    """0666 (files) or 0777 (directories) less the process umask, as open() and mkdir() do."""
    mask = os.umask(0)
    os.umask(mask)
    return (0o777 if directory else 0o666) & ~mask


def write_bytes_atomic(path: Path | str, data: bytes, sync: bool = True) -> Path:
    """Write `data` to `path` via a temporary file in the same directory and a rename.
    `sync=False` skips the fsync: only for files in a `staged_dir`, which makes them all
    durable at once before they appear."""
    path = Path(path)
    with naming(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fchmod(fh.fileno(), default_mode())
                if sync:
                    os.fsync(fh.fileno())
            _check_replaceable_file(path, "output")  # never os.replace over /dev/null or a FIFO
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return path


@contextlib.contextmanager
def naming(path: Path | str) -> Iterator[None]:
    """An OSError of the block that names no file (a write's ENOSPC or EIO, an fsync's)
    names `path`: the CLI's one line must say which output failed."""
    try:
        yield
    except OSError as exc:
        if exc.filename is not None or exc.errno is None:
            raise
        raise OSError(exc.errno, exc.strerror or os.strerror(exc.errno), str(path)) from exc


def write_text_atomic(path: Path | str, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))


def dumps_json(obj: Any) -> str:
    return json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n"


def write_json_atomic(path: Path | str, obj: Any) -> Path:
    return write_text_atomic(path, dumps_json(obj))


def write_csv_atomic(path: Path | str, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return write_text_atomic(path, buf.getvalue())


def read_json(path: Path | str) -> Any:
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def read_regular(path: Path | str, limit: int) -> bytes:
    """The bytes of a file the code reads on its own (a checkpoint, a kept run): opened
    without following a symlink and without blocking (a FIFO planted there must not hang
    the run), and only if it is a regular file of at most `limit` bytes (a link to
    /dev/zero must not be read without bound). Anything else is an OSError naming `path`."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OSError(errno.ELOOP, "a symbolic link, not a regular file", str(path)) from None
        raise
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, "not a regular file", str(path))
        # read what fstat says is there, and one byte more to see it grow: read(n) allocates n
        # bytes up front, so read(limit + 1) asked for 4 GiB for a checkpoint of kilobytes
        data = fh.read(st.st_size + 1) if st.st_size <= limit else b""
        if st.st_size > limit or len(data) > limit:
            raise OSError(errno.EFBIG, f"larger than {limit} bytes", str(path))
    return data


def real_dir(path: Path) -> bool:
    """`path` is a directory itself, not a symlink to one (lstat): the code removes and
    reads files in the directories it made only if they are still what it made."""
    try:
        return stat.S_ISDIR(os.lstat(path).st_mode)
    except FileNotFoundError:
        return False


def check_own_dir(path: Path, what: str) -> None:
    """BadInput unless `path`, a directory this code creates (a shard or work directory),
    is absent or a real directory: a symlink planted there must not lead a --fresh to
    delete files in its target, nor a resume to read them."""
    if os.path.lexists(path) and not real_dir(path):
        raise BadInput(f"{what} {path} is not a directory this command made (a symlink or a file); "
                       "remove it yourself and run again")


# Temporary names: mkstemp/mkdtemp's random part is 8 characters of these.
_RANDOM = r"[a-z0-9_]{8}"


def remove_leftovers(directory: Path, name: str) -> None:
    """Remove what a killed run left of its atomic writes in `directory`: the temporaries
    `.N.XXXXXXXX.tmp` and `.N.XXXXXXXX.old` (files, or staged directories) of the outputs
    whose name N fully matches the regular expression `name`. Only those names: nothing
    of anyone else's, and never through a symlink. Call it holding the output's lock."""
    pattern = re.compile(rf"\.(?:{name})\.{_RANDOM}\.(?:tmp|old)")
    if not real_dir(directory):
        return
    with os.scandir(directory) as entries:
        stale = [e for e in entries if pattern.fullmatch(e.name)]
    for entry in stale:
        with contextlib.suppress(FileNotFoundError):
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(entry.path)
            else:
                os.unlink(entry.path)


def work_dir(out: Path) -> Path:
    """Where a stage keeps its work in progress: beside `out` (dvc deletes a stage's
    outputs before it runs; the work must survive that to resume); the .ckpt suffix keeps
    it out of git and DVC."""
    return out.parent / f".{out.name}.ckpt"


@contextlib.contextmanager
def staged_dir(dst: Path | str) -> Iterator[Path]:
    """Yield an empty temporary sibling directory of `dst` to write a whole set of files
    into. When the block ends normally the sibling replaces `dst` (which then holds exactly
    what was written, and the `.gitignore` dst held: DVC's, not the stage's); when it
    raises, the sibling is removed and `dst` is untouched."""
    dst = Path(dst)
    with naming(dst):
        dst.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=dst.parent, prefix=f".{dst.name}.", suffix=".tmp"))
        try:
            yield tmp
            keep_gitignore(dst, tmp)
            sync_tree(tmp)  # everything in it is on disk before it replaces dst
            os.chmod(tmp, default_mode(directory=True))
            replace_dir(tmp, dst)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def keep_gitignore(old: Path, new: Path) -> None:
    """Carry `old`'s .gitignore (a regular file, as DVC writes one into an output directory
    to keep its outputs out of git) over into `new`, unless `new` has one of its own: a
    stage replaces what it wrote, not the repository's bookkeeping."""
    src, dst = old / ".gitignore", new / ".gitignore"
    if os.path.lexists(dst) or not os.path.isdir(old) or os.path.islink(old):
        return
    with contextlib.suppress(OSError):
        if stat.S_ISREG(os.lstat(src).st_mode) and os.lstat(src).st_size <= 1 << 20:
            shutil.copyfile(src, dst, follow_symlinks=False)


def _libc_syncfs():
    try:
        return ctypes.CDLL("libc.so.6", use_errno=True).syncfs
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        return None


_SYNCFS = _libc_syncfs()


def sync_tree(root: Path) -> None:
    """Make every file under directory `root` durable. On Linux one syncfs(2) of its file
    system: a single journal commit, where an fsync per file costs one each (~3 ms apiece
    on this project's machine, a fifth of a short training run that writes 100 policies).
    Elsewhere (or if syncfs fails), an fsync per file."""
    fd = os.open(root, os.O_RDONLY)
    try:
        if _SYNCFS is not None and _SYNCFS(fd) == 0:
            return
    finally:
        os.close(fd)
    for dirpath, _, names in os.walk(root):
        for name in names:
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)


def replace_dir(src: Path, dst: Path) -> None:
    """Rename directory `src` to `dst`, replacing whatever `dst` was. rename(2) cannot
    replace a non-empty directory, so the old one is first renamed aside, then removed."""
    if not (dst.exists() or dst.is_symlink()):
        os.rename(src, dst)
        return
    old = Path(tempfile.mkdtemp(dir=dst.parent, prefix=f".{dst.name}.", suffix=".old"))
    try:
        os.rename(dst, old / "x")
    except BaseException:
        old.rmdir()  # a mount point or a busy directory: no leftover beside it
        raise
    try:
        os.rename(src, dst)
    except BaseException:
        os.rename(old / "x", dst)  # put the old one back
        old.rmdir()
        raise
    shutil.rmtree(old)


def _nearest_existing(path: Path) -> Path:
    p = path
    while not (p.exists() or p.is_symlink()) and p != p.parent:
        p = p.parent
    return p


def _check_names(path: Path, option: str) -> None:
    base = _nearest_existing(path.parent if path.name else path)
    try:
        name_max = os.pathconf(base if base.is_dir() else base.parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    for part in path.parts:
        if len(os.fsencode(part)) + NAME_MARGIN > name_max:
            raise BadInput(
                f"{option} {path}: the name {part[:40]!r}... is {len(os.fsencode(part))} bytes; "
                f"names may have at most {name_max - NAME_MARGIN} bytes here"
            )


def _check_parent_writable(path: Path, option: str) -> None:
    """The nearest existing ancestor of `path` must be a directory we can create files in:
    tried for real (a temporary file, removed at once), since permission bits do not say
    what root may do on a read-only file system."""
    base = _nearest_existing(path.parent)
    if not base.is_dir():
        raise BadInput(f"{option} {path}: {base} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".cpreplicate-probe.")
    except OSError as exc:
        raise BadInput(f"{option} {path}: cannot create files in {base} ({exc.strerror})") from exc
    os.close(fd)
    os.unlink(probe)


@dataclass(frozen=True)
class Kind:
    """What a stage's output directory holds, so that it replaces only its own: `what`
    names it in messages; `markers` are (glob under the directory, JSON key) pairs, one of
    which must match a JSON object file holding that key."""

    what: str
    markers: tuple[tuple[str, str], ...]


# a training run's summary holds its params (a leader summary has gamma too, but no params)
TRAIN_RUN = Kind("a training run (summary.json)", (("summary.json", "params"),))
BASELINE_RUN = Kind("a baseline run (metrics.json)", (("metrics.json", "controller"),))
LEADER_RUN = Kind("a leader stage's output (CONFIG/summary.json)", (("*/summary.json", "algorithm"),))
SENSITIVITY_RUN = Kind("a sensitivity study (pilot.json, evals.json, scores.json, runs/)",
                       (("scores.json", "resamples"), ("pilot.json", "chosen"), ("evals.json", "cells"),
                        ("runs/*/gamma-*/summary.json", "params")))
STUDY_RUNS = Kind("a sensitivity study's runs (CELL/gamma-G/summary.json)", (("*/gamma-*/summary.json", "params"),))
FIGURES = Kind("a figures directory (manifest.json)", (("manifest.json", "not_rendered"),))
MARKER_LIMIT = 64 << 20  # bytes of a marker file read to find its key
_MARKER_FILES = 16  # marker files tried per pattern


def _has_marker(path: Path, kind: Kind) -> bool:
    for pattern, key in kind.markers:
        for i, found in enumerate(sorted(path.glob(pattern))):
            if i == _MARKER_FILES:
                break
            try:
                blob = json.loads(read_regular(found, MARKER_LIMIT))
            except (OSError, ValueError, RecursionError):
                continue
            if isinstance(blob, dict) and key in blob:
                return True
    return False


def _is_repository_root(path: Path) -> bool:
    return any(os.path.lexists(path / name) for name in (".git", ".dvc", "dvc.yaml"))


def check_replaceable_dir(path: Path, kind: Kind, option: str = "--out") -> None:
    """BadInput (one line naming the path and what may be replaced) unless the stage may
    replace directory `path` whole: a new path, an empty directory (a `.gitignore` aside),
    or one holding `kind`'s marker. Never the working directory or a parent of it, a mount point, a repository
    root or a symlink, whatever they hold: rmtree and rename must not reach them."""
    if not os.path.lexists(path):
        return

    def refuse(why: str) -> BadInput:
        return BadInput(f"{option} {path} {why}; give a new or empty directory or one holding {kind.what}")

    if os.path.islink(path):
        raise refuse("is a symlink")
    real, cwd = path.resolve(), Path.cwd().resolve()
    if real == cwd or real in cwd.parents:
        raise refuse("is the working directory or one of its parents")
    if os.path.ismount(real):
        raise refuse("is a mount point")
    if _is_repository_root(real):
        raise refuse("is a repository root")
    with os.scandir(path) as entries:
        # DVC's own .gitignore is left in an output directory whose outputs `dvc repro`
        # removed before rerunning the stage (data/baseline/NAME/): that directory is empty
        empty = all(e.name == ".gitignore" and e.is_file(follow_symlinks=False) for e in entries)
    if not empty and not _has_marker(path, kind):
        raise refuse(f"holds files that are not {kind.what}, which it would replace")


def check_output_dir(path: Path | str, option: str = "--out", kind: Kind | None = None) -> Path:
    """Raise BadInput (one line naming the path) unless `path` can become an output
    directory: not an existing file, a short enough name, a writable place; and, with
    `kind`, one the stage may replace (check_replaceable_dir)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise BadInput(f"{option} {path} is an existing file; give a directory path")
    if kind is not None:
        check_replaceable_dir(path, kind, option)
    _check_names(path, option)
    _check_parent_writable(path / "x" if path.is_dir() else path, option)
    return path


def _check_replaceable_file(path: Path, option: str) -> None:
    """A file output goes to a new path or over a regular file only: os.replace over a
    device node, a FIFO or a symlink would replace it (as root, /dev/null itself)."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    if not stat.S_ISREG(mode):
        what = "a symlink" if stat.S_ISLNK(mode) else "a directory" if stat.S_ISDIR(mode) else \
            "a device, FIFO or socket"
        raise BadInput(f"{option} {path} is {what}; give a new path or a regular file")


def check_output_file(path: Path | str, option: str = "--out") -> Path:
    """Raise BadInput (one line naming the path) unless `path` can be written as a file."""
    path = Path(path)
    if path.is_dir():
        raise BadInput(f"{option} {path} is an existing directory; give a file path")
    _check_replaceable_file(path, option)
    _check_names(path, option)
    _check_parent_writable(path, option)
    return path


def lock_path(out: Path) -> Path:
    out = Path(os.path.abspath(out))
    return out.parent / f".{out.name}.lock"


@contextlib.contextmanager
def output_lock(out: Path | str, option: str = "--out") -> Iterator[Path]:
    """Hold an exclusive flock on `.NAME.lock` beside output `out` for the block: a second
    command on the same output refuses (BadInput, one line) instead of racing this one.
    The lock file is removed after, and so is every directory made for it that is still
    empty (a command refused after it locked leaves nothing behind); a waiter that locked a
    file removed meanwhile tries again on the new one, so two holders never coexist."""
    lock = lock_path(Path(out))
    with naming(lock):
        made = [d for d in (lock.parent, *lock.parent.parents) if not os.path.lexists(d)]  # deepest first
        lock.parent.mkdir(parents=True, exist_ok=True)
        while True:
            try:
                fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC,
                             default_mode())
            except OSError as exc:
                if exc.errno in (errno.ELOOP, errno.ENXIO, errno.EISDIR):
                    raise BadInput(f"{option} {out}: its lock {lock} is not a regular file; remove it") from None
                raise
            try:
                if not stat.S_ISREG(os.fstat(fd).st_mode):
                    raise BadInput(f"{option} {out}: its lock {lock} is not a regular file; remove it")
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise BadInput(f"{option} {out} is in use by another cpreplicate command (it holds {lock}); "
                               "wait for it to end or stop it") from None
            except BaseException:
                os.close(fd)
                raise
            try:
                same = os.path.samestat(os.fstat(fd), os.lstat(lock))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
    try:
        yield lock
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)
        for d in made:  # only while empty: the output (or anyone's file) in it keeps it
            with contextlib.suppress(OSError):
                os.rmdir(d)


@contextlib.contextmanager
def claim_output_dir(out: Path | str, kind: Kind, option: str = "--out") -> Iterator[Path]:
    """What a stage does before any work on its output directory: check it may replace it,
    lock it, and remove its own leftover temporaries beside it (a killed run's)."""
    out = check_output_dir(out, option, kind)
    with output_lock(out, option):
        remove_leftovers(out.parent, re.escape(out.name))
        yield out
