"""Where tensors go: the one reading of a ``device`` setting (``auto``, ``cpu``, ``cuda``, ``cuda:N``)
that the prior, the learner and the executors share. torch is imported only when a device is asked for."""

from __future__ import annotations

from forge.errors import ConfigError


def default_device() -> str:
    """``cuda`` when torch sees a GPU, else ``cpu``."""
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        return "cpu"
    return "cuda" if torch.cuda.is_available() else "cpu"


def resolve_device(device: str | None) -> str:
    """``auto`` (or None) -> :func:`default_device`; a CUDA device asked for where torch sees none is a
    :class:`ConfigError` that says how to run on the CPU instead."""
    if device in (None, "auto"):
        return default_device()
    if str(device).startswith("cuda") and default_device() != "cuda":
        raise ConfigError(f"device {device!r} was asked for but torch sees no GPU; use --set device=cpu")
    return str(device)
