"""Reading the project's YAML files (params.yaml, paper/published.yaml) as DVC reads YAML:
ruamel.yaml's safe loader, YAML 1.2, duplicate keys an error, with bounds on size, depth,
values and scalar length checked before anything is composed. Every problem is one
BadInput line."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cpreplicate.errors import BadInput

MAX_PARAMS_BYTES = 1 << 20
MAX_YAML_DEPTH = 32
MAX_SCALAR_CHARS = 1_000
MAX_YAML_NODES = 100_000
QUOTE_CHARS = 200  # what an error message quotes of the input, at most


def quote(value: object) -> str:
    """repr(value), cut to QUOTE_CHARS characters: a message is one readable line."""
    text = repr(value)
    return text if len(text) <= QUOTE_CHARS else text[: QUOTE_CHARS - 3] + "..."


def _yaml():
    from ruamel.yaml import YAML

    y = YAML(typ="safe", pure=True)  # pure: the event scan below uses the same parser
    y.version = (1, 2)
    y.allow_duplicate_keys = False  # the default; said here because it is a guarantee
    return y


def _scan_yaml(text: str) -> None:
    """Refuse, before composing, what the event stream shows: an alias, nesting deeper than
    MAX_YAML_DEPTH, a scalar longer than MAX_SCALAR_CHARS, more than MAX_YAML_NODES nodes."""
    from ruamel.yaml import events

    depth = nodes = 0
    for ev in _yaml().parse(text):
        if isinstance(ev, events.AliasEvent):
            raise BadInput(f"line {ev.start_mark.line + 1}: an alias (*{ev.anchor}); these files may not use aliases")
        if isinstance(ev, (events.MappingStartEvent, events.SequenceStartEvent)):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise BadInput(f"line {ev.start_mark.line + 1}: nested deeper than {MAX_YAML_DEPTH} levels")
        elif isinstance(ev, (events.MappingEndEvent, events.SequenceEndEvent)):
            depth -= 1
        if isinstance(ev, (events.ScalarEvent, events.MappingStartEvent, events.SequenceStartEvent)):
            nodes += 1
            if nodes > MAX_YAML_NODES:
                raise BadInput(f"more than {MAX_YAML_NODES} values; these files are small")
            if isinstance(ev, events.ScalarEvent) and len(ev.value) > MAX_SCALAR_CHARS:
                raise BadInput(f"line {ev.start_mark.line + 1}: a value of {len(ev.value)} characters "
                               f"({quote(ev.value[:40])}); at most {MAX_SCALAR_CHARS}")


def _read_yaml(text: str):
    """The document as DVC reads it: ruamel.yaml's safe loader, YAML 1.2, duplicate keys an
    error, after `_scan_yaml`. Raises BadInput (bounds) or ruamel's YAMLError."""
    _scan_yaml(text)
    return _yaml().load(text)


def _yaml_error(exc: Exception) -> str:
    """A ruamel error as one short line: what is wrong and where, never the input itself."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    what = " ".join(str(getattr(exc, "problem", None) or exc.__class__.__name__).split())
    return f"{exc.__class__.__name__}: {where}{what}"[:QUOTE_CHARS]


def read_yaml_file(path: Path, kind: str) -> Any:
    """A project YAML file (params.yaml, paper/published.yaml) as DVC reads YAML (`_read_yaml`:
    YAML 1.2, duplicate keys an error, bounded), at most MAX_PARAMS_BYTES of UTF-8. Every
    problem is one BadInput line naming the file; `kind` names such files in it."""
    from ruamel.yaml import YAMLError

    try:
        if path.stat().st_size > MAX_PARAMS_BYTES:
            raise BadInput(f"{path}: larger than {MAX_PARAMS_BYTES} bytes; {kind} are small")
        return _read_yaml(path.read_text(encoding="utf-8"))
    except BadInput as exc:
        raise BadInput(f"{path}: {exc}" if not str(exc).startswith(f"{path}: ") else str(exc)) from exc
    except UnicodeDecodeError as exc:
        raise BadInput(f"{path}: not UTF-8 text (byte {exc.start}); {kind} are UTF-8 YAML") from exc
    except OSError as exc:
        raise BadInput(f"{path}: cannot read ({exc.strerror})") from exc
    except (YAMLError, RecursionError, ValueError) as exc:  # ValueError: a scalar no constructor can build
        raise BadInput(f"{path}: not valid YAML ({_yaml_error(exc)})") from exc
