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
import io
import json
import os
import shutil
import tempfile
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
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fchmod(fh.fileno(), default_mode())
            if sync:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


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


def work_dir(out: Path) -> Path:
    """Where a stage keeps its work in progress: beside `out` (dvc deletes a stage's
    outputs before it runs; the work must survive that to resume); the .ckpt suffix keeps
    it out of git and DVC."""
    return out.parent / f".{out.name}.ckpt"


@contextlib.contextmanager
def staged_dir(dst: Path | str) -> Iterator[Path]:
    """Yield an empty temporary sibling directory of `dst` to write a whole set of files
    into. When the block ends normally the sibling replaces `dst` (which then holds exactly
    what was written); when it raises, the sibling is removed and `dst` is untouched."""
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=dst.parent, prefix=f".{dst.name}.", suffix=".tmp"))
    try:
        yield tmp
        sync_tree(tmp)  # everything in it is on disk before it replaces dst
        os.chmod(tmp, default_mode(directory=True))
        replace_dir(tmp, dst)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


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
    os.rename(dst, old / "x")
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


def check_output_dir(path: Path | str, option: str = "--out") -> Path:
    """Raise BadInput (one line naming the path) unless `path` can become an output
    directory: not an existing file, a short enough name, a writable place."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise BadInput(f"{option} {path} is an existing file; give a directory path")
    _check_names(path, option)
    _check_parent_writable(path / "x" if path.is_dir() else path, option)
    return path


def check_output_file(path: Path | str, option: str = "--out") -> Path:
    """Raise BadInput (one line naming the path) unless `path` can be written as a file."""
    path = Path(path)
    if path.is_dir():
        raise BadInput(f"{option} {path} is an existing directory; give a file path")
    _check_names(path, option)
    _check_parent_writable(path, option)
    return path
