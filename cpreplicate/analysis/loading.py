"""The analysis layer's inputs, read and validated once: the published claims
(paper/published.yaml, params report.published) and the reference loop's timing
(paper/reference_timing.json, params report.reference_timing)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from cpreplicate.analysis.claims import Published, error_line
from cpreplicate.dataio.yamlfile import read_yaml_file
from cpreplicate.errors import BadInput


def load_published(path: Path | str) -> Published:
    """published.yaml as a Published: every key known, every value in its vocabulary, every
    claim's check fit for its kind, every claim it names a claim. BadInput, one line, naming
    the first problem and what is allowed."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"{path}: published numbers file not found")
    raw: Any = read_yaml_file(path, "published numbers files")  # as params.yaml: YAML 1.2, no duplicate keys
    if not isinstance(raw, dict):
        raise BadInput(f"{path}: expected a mapping with a 'claims' list")
    try:
        return Published.model_validate(raw)
    except ValidationError as exc:
        raise BadInput(f"{path}: {error_line(exc, raw)}") from None


def load_reference_timing(path: Path | str | None) -> dict | None:
    """paper/reference_timing.json (written by benchmarks/reference_timing.py): the
    paper-style loop's time per step on the machine that measured it. None if absent."""
    if path is None or not Path(path).is_file():
        return None
    try:
        raw = json.loads(Path(path).read_text(encoding="utf-8"))
    except ValueError as exc:
        raise BadInput(f"{path}: not valid JSON ({exc.__class__.__name__})") from exc
    sps = raw.get("seconds_per_step") if isinstance(raw, dict) else None
    if isinstance(sps, bool) or not isinstance(sps, (int, float)) or not 0 < sps < float("inf"):
        raise BadInput(f"{path}: expected a mapping with a positive number 'seconds_per_step'")
    return raw
