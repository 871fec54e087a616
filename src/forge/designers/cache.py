"""A disk cache of LLM replies, so a resumed or repeated run never pays for the same answer twice.

The key is the SHA-256 of everything that determines a reply: the model, the full message list, the
temperature, the seed and the attempt number (a repair is a different request from the first ask).
Each entry is one small JSON file written atomically, so a run killed mid-write leaves either no
entry or a whole one, and several worker threads (or processes) can share one folder safely.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any, Mapping, Sequence

from forge.io import atomic_write_json

log = logging.getLogger(__name__)


def request_key(
    model: str, messages: Sequence[Mapping[str, Any]], temperature: float, seed: int, attempt: int
) -> str:
    payload = {
        "model": model,
        "messages": [dict(m) for m in messages],
        "temperature": float(temperature),
        "seed": int(seed),
        "attempt": int(attempt),
    }
    blob = json.dumps(payload, sort_keys=True, ensure_ascii=False, separators=(",", ":"))
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


class ResponseCache:
    """JSON files ``<dir>/<key[:2]>/<key>.json``; sharded so one folder never holds thousands of files."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)

    def path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.json"

    def get(self, key: str) -> dict[str, Any] | None:
        path = self.path(key)
        try:
            with open(path, encoding="utf-8") as fh:
                entry = json.load(fh)
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:  # a corrupt entry is a miss, not a crash
            log.warning("ignoring unreadable LLM cache entry %s: %s", path, exc)
            return None
        if not isinstance(entry, dict) or not isinstance(entry.get("content"), str):
            return None
        return entry

    def put(self, key: str, entry: Mapping[str, Any]) -> None:
        atomic_write_json(self.path(key), dict(entry))

    def __len__(self) -> int:
        return sum(1 for _ in self.directory.glob("*/*.json")) if self.directory.is_dir() else 0
