"""Policy checkpoints: tensors as safetensors plus a JSON header, loadable without pickle.

A :class:`Checkpoint` is plain data (bytes-serialisable), so a worker on another machine can send it
back to the driver, which alone writes the run directory.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from forge.errors import ForgeError
from forge.io import atomic_write_bytes, atomic_write_json, read_json, tensors_from_bytes, tensors_to_bytes

TENSORS_FILE = "model.safetensors"
META_FILE = "checkpoint.json"


@dataclass
class Checkpoint:
    """``kind`` names the learner that can resume it (``"forge-sf"`` or ``"sb3-sac"``)."""

    kind: str
    tensors: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def of(cls, kind: str, tensors: dict[str, Any], meta: dict[str, Any]) -> "Checkpoint":
        """A checkpoint of live training tensors: detached host copies, so it neither changes when
        training goes on nor needs a GPU where it is sent (a Ray driver may have none)."""
        return cls(kind=kind, tensors={k: v.detach().to("cpu", copy=True) for k, v in tensors.items()}, meta=dict(meta))

    def save(self, directory: str | Path) -> Path:
        directory = Path(directory)
        atomic_write_bytes(directory / TENSORS_FILE, tensors_to_bytes(self.tensors))
        atomic_write_json(directory / META_FILE, {"kind": self.kind, "meta": self.meta})
        return directory

    @classmethod
    def load(cls, directory: str | Path, device: str = "cpu") -> "Checkpoint":
        directory = Path(directory)
        if not (directory / META_FILE).is_file() or not (directory / TENSORS_FILE).is_file():
            raise ForgeError(
                f"{directory} is not a FORGE checkpoint (expected {META_FILE} and {TENSORS_FILE}); "
                "pass an individual's checkpoint folder from a run directory"
            )
        header = read_json(directory / META_FILE)
        tensors = tensors_from_bytes((directory / TENSORS_FILE).read_bytes(), device)
        return cls(kind=header["kind"], tensors=tensors, meta=header.get("meta", {}))

    def to_bytes(self) -> bytes:
        header = json.dumps({"kind": self.kind, "meta": self.meta}).encode("utf-8")
        return len(header).to_bytes(8, "little") + header + tensors_to_bytes(self.tensors)

    @classmethod
    def from_bytes(cls, data: bytes, device: str = "cpu") -> "Checkpoint":
        n = int.from_bytes(data[:8], "little")
        header = json.loads(data[8 : 8 + n].decode("utf-8"))
        return cls(kind=header["kind"], tensors=tensors_from_bytes(data[8 + n :], device), meta=header.get("meta", {}))
