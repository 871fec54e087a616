"""Atomic file writes and tensor files shared by every package that writes to disk.

Everything FORGE writes into a run or prior directory goes through these helpers: the bytes land in a
temporary file in the same directory and are renamed over the target, so a process killed at any
moment leaves either the old file or the new one, never half of one.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from forge.errors import DamagedFileError


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; run and prior dirs are meant to be shared
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def to_json(obj: Any) -> str:
    return json.dumps(obj, indent=2, sort_keys=True, default=_json_default)


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    return atomic_write_text(path, to_json(obj) + "\n")


def read_json(path: str | Path) -> Any:
    """The JSON value in ``path``; a file that is not JSON (cut short by a crash, edited, not FORGE's)
    raises :class:`~forge.errors.DamagedFileError` naming it, instead of a bare decoding error."""
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except json.JSONDecodeError as exc:
        raise DamagedFileError(f"{path} is damaged: not valid JSON ({exc.msg} at line {exc.lineno}); "
                               "restore it from a copy") from None
    except UnicodeDecodeError:
        raise DamagedFileError(f"{path} is damaged: not text; restore it from a copy") from None


def atomic_save_npy(path: str | Path, array: np.ndarray) -> Path:
    """Save one array as ``.npy`` (memory-mappable with ``np.load(path, mmap_mode="r")``), atomically."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    return atomic_write_bytes(path, buf.getvalue())


def atomic_torch_save(path: str | Path, obj: Any) -> Path:
    """``torch.save`` of state dicts, tensors and plain values (a training checkpoint), atomically;
    read it back with ``torch.load(path, weights_only=True)``."""
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    return atomic_write_bytes(path, buf.getvalue())


def tensors_to_bytes(tensors: Mapping[str, Any], metadata: Mapping[str, str] | None = None) -> bytes:
    """Serialise torch tensors or NumPy arrays with safetensors (no pickle)."""
    import torch
    from safetensors.torch import save

    as_torch = {
        k: (v.detach().cpu().contiguous() if isinstance(v, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(v)))
        for k, v in tensors.items()
    }
    return save(as_torch, metadata=dict(metadata) if metadata else None)


def tensors_from_bytes(data: bytes, device: str = "cpu") -> dict[str, Any]:
    from safetensors.torch import load

    return {k: v.to(device) for k, v in load(data).items()}


def save_tensors(path: str | Path, tensors: Mapping[str, Any]) -> Path:
    return atomic_write_bytes(path, tensors_to_bytes(tensors))


def load_tensors(path: str | Path, device: str = "cpu") -> dict[str, Any]:
    return tensors_from_bytes(Path(path).read_bytes(), device)
