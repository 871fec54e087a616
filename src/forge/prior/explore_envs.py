"""The environments an exploration runs its episodes in, built once and reused where that is provably
the same as building each episode's afresh."""

from __future__ import annotations

from typing import Any, Callable


def _spec_key(env: Any) -> str | None:
    spec = getattr(env, "spec", None)
    if spec is None:
        return None
    return f"{spec.id}|{sorted((spec.kwargs or {}).items())!r}|{type(env).__name__}"


def env_kind(env: Any) -> str:
    """Which of an embodiment's exploration envs ``env`` is (its registered id and arguments, else its
    class): stored states may only be restored into an env of the same kind."""
    return _spec_key(env) or type(getattr(env, "unwrapped", env)).__name__


class ExploreEnvs:
    """Reuses exploration envs across episodes when ``make_explore_env`` provably cycles.

    An embodiment's ``make_explore_env(i)`` may vary with the episode index (the humanoid alternates
    upright and supine starts). Building a MuJoCo env costs tens of milliseconds and prints compiler
    warnings, so the first four indices are probed: one distinct spec -> one env for every episode;
    specs alternating with period 2 -> two envs; anything else -> a fresh env per episode. Resetting
    with the episode's seed makes a reused env start exactly as a fresh one would.
    """

    def __init__(self, make: Callable[[int], Any]):
        self.make = make
        self.cycle: list[Any] | None = None
        probes = [make(i) for i in range(4)]
        keys = [_spec_key(e) for e in probes]
        if None not in keys and len(set(keys)) == 1:
            self.cycle = probes[:1]
        elif None not in keys and keys[0] == keys[2] and keys[1] == keys[3] and keys[0] != keys[1]:
            self.cycle = probes[:2]
        for e in probes:
            if self.cycle is None or all(e is not c for c in self.cycle):
                e.close()

    def get(self, episode: int) -> Any:
        if self.cycle is not None:
            return self.cycle[episode % len(self.cycle)]
        return self.make(episode)

    def release(self, env: Any) -> None:
        if self.cycle is None:
            env.close()

    def close(self) -> None:
        for e in self.cycle or []:
            e.close()
        self.cycle = None
