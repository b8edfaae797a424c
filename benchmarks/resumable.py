"""JSON-lines output that a benchmark series can resume: each finished case is one line, appended as it ends."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Hashable


def finished(out: Path | None, key: Callable[[dict[str, Any]], Hashable]) -> set:
    """The keys of the cases already in ``out`` (empty without a file)."""
    if out is None or not out.exists():
        return set()
    return {key(json.loads(line)) for line in out.read_text().splitlines() if line.strip()}


def emit(row: dict[str, Any], out: Path | None) -> None:
    """Print ``row`` as one JSON line and append it to ``out`` if given."""
    line = json.dumps(row, default=str)
    print(line, flush=True)
    if out is not None:
        with out.open("a") as f:
            f.write(line + "\n")
