"""Episodic transition storage for the skill prior and for offline relabeling.

The buffer keeps whole episodes, contiguous, so that HILP goals can be drawn from the future of the
same episode. Besides observations and actions it stores every reward input of every task of the
embodiment, read from the simulator after each step, so that a reward program relabeling the buffer
offline sees exactly the variables it would see online. ``observation`` (the post-step observation)
and ``action`` are not stored twice: they are views of ``next_observations`` and ``actions``.

On disk a buffer is a directory of ``.npy`` files (one per array, each written atomically) plus
``buffer.json``; :meth:`EpisodeBuffer.load` memory-maps them so a large buffer costs no RAM until read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from forge.errors import ForgeError
from forge.io import atomic_save_npy, atomic_write_json, read_json

ALIASES = {"observation": "next_observations", "action": "actions"}
"""Reward-input names that are views of core arrays rather than stored fields."""

META_FILE = "buffer.json"
CORE = ("observations", "next_observations", "actions", "terminated", "truncated", "episode_ids")


class EpisodeBufferError(ForgeError):
    """A buffer directory is missing, incomplete or inconsistent."""


@dataclass
class EpisodeView:
    start: int
    stop: int
    source: str

    @property
    def length(self) -> int:
        return self.stop - self.start


class EpisodeBuffer:
    """Transitions of whole episodes; row ``i`` is (s_i, a_i, s'_i, terminated_i, truncated_i, fields[i]).

    Rows of one episode are contiguous and in time order. ``valid`` marks, per field, rows whose value
    was actually read from a simulator: expert data without simulator state may lack some fields (they
    are NaN there); see :meth:`complete_mask`.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        field_shapes: Mapping[str, tuple[int, ...]] | None = None,
        capacity: int = 1024,
    ):
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.field_shapes = {k: tuple(v) for k, v in (field_shapes or {}).items() if k not in ALIASES}
        self._n = 0
        cap = max(int(capacity), 1)
        self._arrays: dict[str, np.ndarray] = {
            "observations": np.zeros((cap, self.obs_dim), np.float32),
            "next_observations": np.zeros((cap, self.obs_dim), np.float32),
            "actions": np.zeros((cap, self.act_dim), np.float32),
            "terminated": np.zeros(cap, bool),
            "truncated": np.zeros(cap, bool),
            "episode_ids": np.zeros(cap, np.int64),
        }
        self._fields = {k: np.zeros((cap, *s), np.float32) for k, s in self.field_shapes.items()}
        self._valid = {k: np.zeros(cap, bool) for k in self.field_shapes}
        self.episode_starts: list[int] = []
        self.episode_sources: list[str] = []
        self.meta: dict[str, Any] = {}

    # ------------------------------------------------------------------ arrays
    def __len__(self) -> int:
        return self._n

    @property
    def observations(self) -> np.ndarray:
        return self._arrays["observations"][: self._n]

    @property
    def next_observations(self) -> np.ndarray:
        return self._arrays["next_observations"][: self._n]

    @property
    def actions(self) -> np.ndarray:
        return self._arrays["actions"][: self._n]

    @property
    def terminated(self) -> np.ndarray:
        return self._arrays["terminated"][: self._n]

    @property
    def truncated(self) -> np.ndarray:
        return self._arrays["truncated"][: self._n]

    @property
    def episode_ids(self) -> np.ndarray:
        return self._arrays["episode_ids"][: self._n]

    @property
    def fields(self) -> dict[str, np.ndarray]:
        """Every reward input by name, ``observation`` and ``action`` included (as views)."""
        out = {k: v[: self._n] for k, v in self._fields.items()}
        out["observation"] = self.next_observations
        out["action"] = self.actions
        return out

    @property
    def valid(self) -> dict[str, np.ndarray]:
        return {k: v[: self._n] for k, v in self._valid.items()}

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(sorted([*self.field_shapes, *ALIASES]))

    @property
    def num_episodes(self) -> int:
        return len(self.episode_starts)

    def episodes(self) -> list[EpisodeView]:
        stops = [*self.episode_starts[1:], self._n]
        return [EpisodeView(a, b, s) for a, b, s in zip(self.episode_starts, stops, self.episode_sources)]

    def episode_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-row index of the first and last row of that row's episode (what goal sampling needs)."""
        starts = np.asarray(self.episode_starts, np.int64)
        stops = np.asarray([*self.episode_starts[1:], self._n], np.int64)
        lengths = stops - starts
        return np.repeat(starts, lengths), np.repeat(stops - 1, lengths)

    # ------------------------------------------------------------------ writing
    def _grow(self, need: int) -> None:
        cap = self._arrays["observations"].shape[0]
        if need <= cap:
            return
        new_cap = max(need, 2 * cap)

        def grow(a: np.ndarray) -> np.ndarray:
            b = np.zeros((new_cap, *a.shape[1:]), a.dtype)
            b[: self._n] = a[: self._n]
            return b

        self._arrays = {k: grow(v) for k, v in self._arrays.items()}
        self._fields = {k: grow(v) for k, v in self._fields.items()}
        self._valid = {k: grow(v) for k, v in self._valid.items()}

    def add_episode(
        self,
        observations: np.ndarray,
        actions: np.ndarray,
        next_observations: np.ndarray,
        terminated: np.ndarray | bool,
        truncated: np.ndarray | bool,
        fields: Mapping[str, np.ndarray] | None = None,
        source: str = "rnd",
    ) -> int:
        """Append one episode of ``T`` transitions; ``terminated``/``truncated`` may be per-row arrays or
        flags for the last row. Fields not given (or NaN rows) are marked invalid. Returns the episode id."""
        obs = np.asarray(observations, np.float32).reshape(-1, self.obs_dim)
        t = obs.shape[0]
        if t == 0:
            raise EpisodeBufferError("cannot add an empty episode")
        act = np.asarray(actions, np.float32).reshape(t, self.act_dim)
        nxt = np.asarray(next_observations, np.float32).reshape(t, self.obs_dim)

        def flags(x: np.ndarray | bool) -> np.ndarray:
            x = np.asarray(x, bool)
            if x.ndim == 0:
                out = np.zeros(t, bool)
                out[-1] = bool(x)
                return out
            return x.reshape(t)

        ep = self.num_episodes
        a, b = self._n, self._n + t
        self._grow(b)
        self._arrays["observations"][a:b] = obs
        self._arrays["next_observations"][a:b] = nxt
        self._arrays["actions"][a:b] = act
        self._arrays["terminated"][a:b] = flags(terminated)
        self._arrays["truncated"][a:b] = flags(truncated)
        self._arrays["episode_ids"][a:b] = ep
        given = dict(fields or {})
        for name, shape in self.field_shapes.items():
            if name in given and given[name] is not None:
                value = np.asarray(given[name], np.float32).reshape(t, *shape)
                self._fields[name][a:b] = value
                self._valid[name][a:b] = np.isfinite(value.reshape(t, -1)).all(axis=1)
            else:
                self._fields[name][a:b] = np.nan
                self._valid[name][a:b] = False
        self._n = b
        self.episode_starts.append(a)
        self.episode_sources.append(source)
        return ep

    def extend(self, other: "EpisodeBuffer") -> None:
        """Append every episode of ``other`` (same dimensions; fields missing there become invalid)."""
        if (other.obs_dim, other.act_dim) != (self.obs_dim, self.act_dim):
            raise EpisodeBufferError(
                f"cannot merge buffers of dims {(other.obs_dim, other.act_dim)} and {(self.obs_dim, self.act_dim)}"
            )
        theirs = other.fields
        valid = other.valid
        for ep in other.episodes():
            sl = slice(ep.start, ep.stop)
            fields = {}
            for k in self.field_shapes:
                if k in theirs:
                    v = np.array(theirs[k][sl], np.float32)
                    if k in valid:
                        v[~valid[k][sl]] = np.nan
                    fields[k] = v
            self.add_episode(
                other.observations[sl], other.actions[sl], other.next_observations[sl],
                other.terminated[sl], other.truncated[sl], fields, ep.source,
            )

    # ------------------------------------------------------------------ reading
    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` row indices drawn uniformly with replacement."""
        if self._n == 0:
            raise EpisodeBufferError("cannot sample from an empty buffer")
        return rng.integers(0, self._n, size=int(n))

    def reward_inputs(self, indices: np.ndarray | slice, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """The reward-input variables of the given rows (post-step values, as online)."""
        fields = self.fields
        names = list(names) if names is not None else list(fields)
        missing = [k for k in names if k not in fields]
        if missing:
            raise EpisodeBufferError(f"this buffer stores no reward input {missing}; it stores {sorted(fields)}")
        return {k: np.asarray(fields[k][indices]) for k in names}

    def complete_mask(self, names: Sequence[str] | None = None) -> np.ndarray:
        """Rows where every named field (all by default) was read from a simulator."""
        mask = np.ones(self._n, bool)
        for k, v in self.valid.items():
            if names is None or k in names:
                mask &= v
        return mask

    def sample_goals(
        self, indices: np.ndarray, rng: np.random.Generator, p_future: float = 0.625, geom_p: float = 0.99
    ) -> np.ndarray:
        """HILP goals for rows ``indices``: with prob. ``p_future`` the row of a future state of the same
        episode ``k ~ Geometric(1 - geom_p)`` steps ahead (clipped to the episode's last row), otherwise a
        uniformly random row. The goal observation is ``observations[goal]``."""
        indices = np.asarray(indices, np.int64)
        _, last = self.episode_bounds()
        offsets = rng.geometric(1.0 - geom_p, size=indices.shape)
        future = np.minimum(indices + offsets, last[indices])
        random = rng.integers(0, self._n, size=indices.shape)
        return np.where(rng.random(indices.shape) < p_future, future, random)

    def stats(self) -> dict[str, Any]:
        eps = self.episodes()
        lengths = np.array([e.length for e in eps]) if eps else np.zeros(0)
        sources: dict[str, int] = {}
        for e in eps:
            sources[e.source] = sources.get(e.source, 0) + 1
        return {
            "transitions": self._n,
            "episodes": len(eps),
            "mean_episode_length": float(lengths.mean()) if len(lengths) else 0.0,
            "episodes_by_source": sources,
            "fields": {k: list(v) for k, v in self.field_shapes.items()},
            "incomplete_rows": {k: int((~v).sum()) for k, v in self.valid.items() if (~v).any()},
        }

    def select_episodes(self, episode_indices: Sequence[int]) -> "EpisodeBuffer":
        """A new in-memory buffer with the chosen episodes (e.g. a subset to ship with a small prior)."""
        out = EpisodeBuffer(self.obs_dim, self.act_dim, self.field_shapes, capacity=1)
        eps = self.episodes()
        for i in episode_indices:
            ep = eps[i]
            sl = slice(ep.start, ep.stop)
            fields = {k: np.where(self._valid[k][sl].reshape(-1, *([1] * len(s))), self._fields[k][sl], np.nan)
                      for k, s in self.field_shapes.items()}
            out.add_episode(self.observations[sl], self.actions[sl], self.next_observations[sl],
                            self.terminated[sl], self.truncated[sl], fields, ep.source)
        out.meta = dict(self.meta)
        return out

    # ------------------------------------------------------------------ disk
    def save(self, directory: str | Path) -> Path:
        """One ``.npy`` per array (atomic each), then ``buffer.json`` last: a directory with the JSON is complete."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        for k, v in self._arrays.items():
            atomic_save_npy(directory / f"{k}.npy", v[: self._n])
        for k, v in self._fields.items():
            atomic_save_npy(directory / f"field.{k}.npy", v[: self._n])
            atomic_save_npy(directory / f"valid.{k}.npy", self._valid[k][: self._n])
        atomic_save_npy(directory / "episode_starts.npy", np.asarray(self.episode_starts, np.int64))
        atomic_write_json(
            directory / META_FILE,
            {
                "format": 1,
                "obs_dim": self.obs_dim,
                "act_dim": self.act_dim,
                "transitions": self._n,
                "field_shapes": {k: list(s) for k, s in self.field_shapes.items()},
                "episode_sources": self.episode_sources,
                "meta": self.meta,
            },
        )
        return directory

    @classmethod
    def load(cls, directory: str | Path, mmap: bool = True) -> "EpisodeBuffer":
        """Open a saved buffer; with ``mmap`` the arrays are read-only memory maps (copy on first append)."""
        directory = Path(directory)
        if not (directory / META_FILE).is_file():
            raise EpisodeBufferError(f"{directory} holds no complete buffer (no {META_FILE}); re-run the phase that writes it")
        head = read_json(directory / META_FILE)
        try:
            buf = cls(head["obs_dim"], head["act_dim"], {k: tuple(v) for k, v in head["field_shapes"].items()}, capacity=1)
        except (KeyError, TypeError, AttributeError, ValueError):
            raise EpisodeBufferError(f"{directory / META_FILE} is damaged (not a FORGE buffer description); "
                                     "re-create the buffer") from None
        mode = "r" if mmap else None

        def load(name: str) -> np.ndarray:
            path = directory / f"{name}.npy"
            if not path.is_file():
                raise EpisodeBufferError(f"buffer {directory} lacks {path.name}; the directory is damaged, re-create it")
            try:
                return np.load(path, mmap_mode=mode, allow_pickle=False)
            except (ValueError, OSError, EOFError) as exc:  # cut short ("mmap length is greater ..."), or not .npy
                raise EpisodeBufferError(f"buffer file {path} is damaged ({exc}); re-create the buffer "
                                         "(run the forge pretrain phase that wrote it again)") from None

        buf._arrays = {k: load(k) for k in CORE}
        buf._fields = {k: load(f"field.{k}") for k in buf.field_shapes}
        buf._valid = {k: load(f"valid.{k}") for k in buf.field_shapes}
        buf._n = int(head["transitions"])
        if any(a.shape[0] != buf._n for a in [*buf._arrays.values(), *buf._fields.values()]):
            raise EpisodeBufferError(f"buffer {directory} has arrays of different lengths; re-create it")
        buf.episode_starts = [int(x) for x in load("episode_starts")]
        buf.episode_sources = list(head["episode_sources"])
        buf.meta = dict(head.get("meta", {}))
        return buf


@dataclass
class TorchTransitions:
    """The arrays the training loop samples from, as tensors on the training device.

    Sampling and goal drawing happen entirely in torch, so no per-step NumPy -> torch copies occur.
    """

    obs: Any
    next_obs: Any
    actions: Any
    terminated: Any
    episode_last: Any  # per row: index of the last row of its episode

    @classmethod
    def from_buffer(cls, buffer: EpisodeBuffer, device: str = "cpu") -> "TorchTransitions":
        import torch

        _, last = buffer.episode_bounds()

        def t(a: np.ndarray, dtype: Any = torch.float32) -> Any:
            # a copy: the source may be a read-only memory map, and the device copy is needed anyway
            return torch.tensor(np.asarray(a), dtype=dtype, device=device)

        return cls(
            obs=t(buffer.observations),
            next_obs=t(buffer.next_observations),
            actions=t(buffer.actions),
            terminated=t(buffer.terminated.astype(np.float32)),
            episode_last=t(last, torch.int64),
        )

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def sample(self, n: int, generator: Any) -> Any:
        import torch

        return torch.randint(0, len(self), (n,), device=self.obs.device, generator=generator)

    def sample_goals(self, idx: Any, p_future: float, geom_p: float, generator: Any) -> Any:
        """Same distribution as :meth:`EpisodeBuffer.sample_goals`, in torch."""
        import math

        import torch

        u = torch.rand(idx.shape, device=idx.device, generator=generator).clamp_min_(1e-12)
        offsets = torch.floor(torch.log(u) / math.log(geom_p)).long() + 1  # Geometric(1 - geom_p), >= 1
        future = torch.minimum(idx + offsets, self.episode_last[idx])
        random = torch.randint(0, len(self), idx.shape, device=idx.device, generator=generator)
        pick = torch.rand(idx.shape, device=idx.device, generator=generator) < p_future
        return torch.where(pick, future, random)
