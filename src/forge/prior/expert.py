"""Expert demonstrations: Minari datasets and ``.npz`` files, turned into buffer episodes.

A prior's buffer must hold every reward input, but datasets usually store only observations and
actions. Fields are filled in this order of preference:

1. values the file already has (``.npz`` written by :func:`forge.prior.collect_episodes`);
2. **simulator replay** — from a per-step simulator state in the episode's infos (``infos["state"]``
   or flat ``qpos``/``qvel``/``door_body_pos``, as the D4RL-derived Adroit datasets carry it, set with
   the env's ``set_env_state`` before each step), or else from the episode's recorded reset seed
   (Minari stores it) by resetting with that seed and replaying the actions. A replayed row counts
   only while the replayed observation matches the recorded one (max abs error < 1e-3); rows past a
   divergence fall through to (3);
3. **the observation** — a field that names a slice of the embodiment's observation layout (for
   Adroit: hand_qpos, latch_pos, door_pos/door_hinge, palm_pos, handle_pos, palm_handle_delta,
   door_open) is copied from it; anything else (Adroit joint_velocities/joint_forces) is NaN and
   marked invalid, so :meth:`EpisodeBuffer.complete_mask` can exclude those rows from relabeling.

The buffer's ``meta["expert"]`` records how many episodes took each path.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from forge.errors import ForgeError
from forge.prior.buffer import EpisodeBuffer
from forge.prior.recording import FieldReader

REPLAY_TOL = 1e-3
OBS_ALIASES = {"door_hinge": "door_pos"}
"""Reward inputs equal to another named observation slice."""


class ExpertDataError(ForgeError):
    """Demonstrations that cannot be found or do not fit the embodiment."""


@dataclass
class RawEpisode:
    observations: np.ndarray  # (T, obs)
    actions: np.ndarray  # (T, act)
    next_observations: np.ndarray  # (T, obs)
    terminated: np.ndarray  # (T,)
    truncated: np.ndarray  # (T,)
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    infos: Mapping[str, Any] | None = None  # per-row (T + 1) info arrays, Minari style
    seed: int | None = None
    options: Mapping[str, Any] | None = None


# ---------------------------------------------------------------- sources


def load_npz(path: str | Path) -> list[RawEpisode]:
    """Episodes from ``.npz``: ``observations``, ``actions`` and either ``next_observations`` or not
    (then within-episode successors are used and each episode loses its last step), episode ends from
    ``episode_lengths`` or ``terminated``/``truncated`` (or D4RL's ``terminals``/``timeouts``),
    optional ``field__NAME`` arrays and ``episode_seeds``."""
    path = Path(path)
    if not path.is_file():
        raise ExpertDataError(f"expert file {path} does not exist; pass a .npz written by forge collect or a Minari id")
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    if "observations" not in data or "actions" not in data:
        raise ExpertDataError(f"{path} needs 'observations' and 'actions' arrays; it has {sorted(data)}")
    obs, act = data["observations"].astype(np.float32), data["actions"].astype(np.float32)
    n = obs.shape[0]
    term = data.get("terminated", data.get("terminals", np.zeros(n, bool))).astype(bool).reshape(-1)
    trunc = data.get("truncated", data.get("timeouts", np.zeros(n, bool))).astype(bool).reshape(-1)
    if "episode_lengths" in data:
        lengths = data["episode_lengths"].astype(np.int64)
    else:
        ends = np.flatnonzero(term | trunc) + 1
        if len(ends) == 0 or ends[-1] != n:
            ends = np.append(ends, n)
        lengths = np.diff(np.concatenate([[0], ends]))
    if int(lengths.sum()) != n:
        raise ExpertDataError(f"{path}: episode lengths sum to {int(lengths.sum())} but there are {n} rows")
    fields = {k[len("field__"):]: v for k, v in data.items() if k.startswith("field__")}
    seeds = data.get("episode_seeds")
    episodes: list[RawEpisode] = []
    start = 0
    for i, t in enumerate(lengths):
        sl = slice(start, start + int(t))
        o, a = obs[sl], act[sl]
        if "next_observations" in data:
            nxt = data["next_observations"][sl].astype(np.float32)
            f = {k: v[sl] for k, v in fields.items()}
            te, tr = term[sl], trunc[sl]
        else:  # successors within the episode: the last row has none
            nxt, o, a = o[1:], o[:-1], a[:-1]
            f = {k: v[sl][:-1] for k, v in fields.items()}
            te, tr = term[sl][1:], trunc[sl][1:]
            if len(o) and not (te[-1] or tr[-1]):
                tr = tr.copy()
                tr[-1] = True
        if len(o):
            episodes.append(RawEpisode(o, a, nxt, te, tr, f, seed=None if seeds is None else int(seeds[i])))
        start += int(t)
    return episodes


def _minari_dataset(spec: str) -> Any:
    import minari

    path = Path(spec)
    if path.is_dir():
        data = path / "data" if (path / "data" / "metadata.json").is_file() else path
        if not (data / "metadata.json").is_file():
            raise ExpertDataError(f"{path} is not a Minari dataset directory (no metadata.json)")
        return minari.MinariDataset(data)
    try:
        return minari.load_dataset(spec)
    except FileNotFoundError:
        raise ExpertDataError(
            f"Minari dataset {spec!r} is not available locally; run `minari download {spec}` "
            "(or point MINARI_DATASETS_PATH at a folder that has it)"
        ) from None
    except Exception as exc:  # minari raises assorted errors for bad ids
        raise ExpertDataError(f"cannot load Minari dataset {spec!r}: {exc}") from None


def _slice_infos(infos: Any, n: int) -> dict[str, Any] | None:
    if not isinstance(infos, Mapping) or not infos:
        return None
    return dict(infos)


def load_minari(spec: str, episodes: int | None = None) -> list[RawEpisode]:
    """The first ``episodes`` episodes of a Minari dataset (id or directory), via ``minari``'s own reader."""
    ds = _minari_dataset(spec)
    ids = list(ds.episode_indices)[: episodes if episodes is not None else None]
    metas = list(ds.storage.get_episode_metadata(ids)) if ids else []
    out: list[RawEpisode] = []
    for ep, meta in zip(ds.iterate_episodes(ids), metas):
        obs = ep.observations
        if isinstance(obs, Mapping):
            raise ExpertDataError(f"Minari dataset {spec!r} has dict observations; FORGE priors need flat vectors")
        obs = np.asarray(obs, np.float32)
        out.append(RawEpisode(
            observations=obs[:-1], actions=np.asarray(ep.actions, np.float32), next_observations=obs[1:],
            terminated=np.asarray(ep.terminations, bool), truncated=np.asarray(ep.truncations, bool),
            infos=_slice_infos(ep.infos, len(obs)), seed=meta.get("seed"), options=meta.get("options"),
        ))
    return out


# ---------------------------------------------------------------- fields


def _obs_derived(name: str, shape: tuple[int, ...], nxt: np.ndarray, layout: Mapping[str, tuple[int, int]]) -> np.ndarray | None:
    key = name if name in layout else OBS_ALIASES.get(name)
    if key is None or key not in layout:
        return None
    a, b = layout[key]
    size = int(np.prod(shape, dtype=np.int64)) if shape else 1
    if b - a != size:
        return None
    return nxt[:, a:b].reshape(len(nxt), *shape)


def _states(infos: Mapping[str, Any] | None, n: int) -> list[dict[str, np.ndarray]] | None:
    """Per-row simulator states (rows 0..T) from Minari infos, if present."""
    if not infos:
        return None
    src = infos.get("state") if isinstance(infos.get("state"), Mapping) else infos
    keys = ("qpos", "qvel", "door_body_pos")
    if not all(k in src for k in keys[:2]):
        return None
    arrays = {k: np.asarray(src[k]) for k in keys if k in src}
    if any(len(v) < n for v in arrays.values()):
        return None
    return [{k: v[i] for k, v in arrays.items()} for i in range(n)]


def _replay(env: Any, ep: RawEpisode, reader: FieldReader) -> tuple[dict[str, np.ndarray], np.ndarray, str]:
    """Fields by stepping the simulator; returns (fields, per-row ok mask, method)."""
    base = env.unwrapped
    t = len(ep.actions)
    states = _states(ep.infos, t) if hasattr(base, "set_env_state") else None
    rows: list[dict[str, np.ndarray]] = []
    ok = np.zeros(t, bool)
    if states is not None:
        env.reset(seed=ep.seed)
        for i in range(t):
            base.set_env_state(states[i])
            nxt, r, te, tr, info = base.step(ep.actions[i])
            rows.append(reader(env, nxt, ep.actions[i], dict(info, env_reward=float(r))))
            ok[i] = np.max(np.abs(np.asarray(nxt, np.float32) - ep.next_observations[i])) < REPLAY_TOL
        method = "infos-state"
    elif ep.seed is not None:
        obs, _ = env.reset(seed=int(ep.seed), options=dict(ep.options) if ep.options else None)
        good = np.max(np.abs(np.asarray(obs, np.float32) - ep.observations[0])) < REPLAY_TOL
        for i in range(t):
            nxt, r, te, tr, info = base.step(ep.actions[i])
            rows.append(reader(env, nxt, ep.actions[i], dict(info, env_reward=float(r))))
            good = good and np.max(np.abs(np.asarray(nxt, np.float32) - ep.next_observations[i])) < REPLAY_TOL
            ok[i] = good
        method = "seed-replay"
    else:
        return {}, ok, "observation"
    fields = {k: np.stack([np.asarray(r[k], np.float32).reshape(s) for r in rows]) for k, s in reader.shapes.items()}
    return fields, ok, method


def episodes_to_buffer(episodes: list[RawEpisode], embodiment: str, source: str = "expert") -> EpisodeBuffer:
    """Check dimensions, complete every reward-input field (see the module notes), return a buffer."""
    from forge.tasks import embodiment_tasks, get_embodiment

    emb = get_embodiment(embodiment)
    reader = FieldReader(embodiment_tasks(embodiment))
    buf = EpisodeBuffer(emb.obs_dim, emb.act_dim, reader.shapes, capacity=sum(len(e.actions) for e in episodes) or 1)
    counts: dict[str, int] = {}
    env = None
    try:
        for ep in episodes:
            if ep.observations.shape[-1] != emb.obs_dim or ep.actions.shape[-1] != emb.act_dim:
                raise ExpertDataError(
                    f"demonstrations have obs/act dims {ep.observations.shape[-1]}/{ep.actions.shape[-1]} but embodiment "
                    f"{embodiment!r} has {emb.obs_dim}/{emb.act_dim}; pass data recorded in this embodiment"
                )
            t = len(ep.actions)
            fields: dict[str, np.ndarray] = {}
            missing = [k for k in reader.shapes if k not in ep.fields]
            method = "file"
            replayed, ok = {}, np.zeros(t, bool)
            if missing:
                if env is None and (ep.seed is not None or ep.infos):
                    env = emb.make_explore_env(0)
                replayed, ok, method = _replay(env, ep, reader) if env is not None else ({}, ok, "observation")
                if method != "observation" and not ok.all():
                    method += "+observation"
            for name, shape in reader.shapes.items():
                if name in ep.fields:
                    fields[name] = np.asarray(ep.fields[name], np.float32).reshape(t, *shape)
                    continue
                col = np.full((t, *shape), np.nan, np.float32)
                derived = _obs_derived(name, shape, ep.next_observations, emb.observation_layout)
                if derived is not None:
                    col[:] = derived
                if name in replayed:
                    col[ok] = replayed[name][ok]
                fields[name] = col
            counts[method] = counts.get(method, 0) + 1
            buf.add_episode(ep.observations, ep.actions, ep.next_observations, ep.terminated, ep.truncated, fields, source)
    finally:
        if env is not None:
            env.close()
    buf.meta["expert"] = {"episodes": len(episodes), "transitions": len(buf), "field_sources": counts,
                          "incomplete_rows": buf.stats()["incomplete_rows"]}
    return buf


def load_expert(spec: str, embodiment: str, episodes: int | None = None, seed: int = 0) -> EpisodeBuffer:
    """Demonstrations named by ``spec`` (``.npz`` path, Minari directory or Minari id) as a buffer."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if str(spec).endswith(".npz"):
            raw = load_npz(spec)[: episodes if episodes is not None else None]
        else:
            raw = load_minari(spec, episodes)
    if not raw:
        raise ExpertDataError(f"{spec} contains no episodes")
    buf = episodes_to_buffer(raw, embodiment)
    buf.meta["expert"]["spec"] = str(spec)
    return buf
