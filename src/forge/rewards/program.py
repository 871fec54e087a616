"""``RewardProgram``: an accepted reward, callable per step and able to relabel whole buffers.

Acceptance is a pipeline: extract the code from the LLM text, validate its syntax tree, trial-run
it in a child process on real states, and only then compile it in this process. After acceptance
the program runs in-process (the per-step callable is on the training loop's hot path, and the
relabel path must be fast); a failure at that point raises ``RewardError(stage="runtime")`` with
the traceback, which the executor turns into a failed candidate. Wall-clock containment of a
program that hangs only on states its trial never saw is the executor's job (docs/evolution.md, "Executors").
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from forge.rewards.errors import RewardError
from forge.rewards.extract import extract_source
from forge.rewards.outputs import (
    NONFINITE_POLICIES,
    clean_nonfinite,
    clean_scalar,
    component_numbers,
    reward_number,
    split_output,
)
from forge.rewards.pool import default_workers, evaluate_rows_parallel
from forge.rewards.rows import RowsResult, evaluate_rows, row_lists
from forge.rewards.sampling import sample_reward_inputs
from forge.rewards.sandbox import CompiledProgram, compile_program, user_error
from forge.rewards.trial import TrialReport, run_trial
from forge.rewards.validate import bind_arguments, validate_source
from forge.rewards.vector import (
    CHECK_ROWS,
    LAYOUTS,
    PROBE_ROWS,
    BatchOutput,
    agrees,
    call_batched,
    layouts_for,
    readonly,
    spread,
)

if TYPE_CHECKING:
    from forge.tasks.spec import TaskSpec

log = logging.getLogger("forge.rewards")


@dataclass(frozen=True)
class RewardConfig:
    """Limits and policies for reward programs.

    ``nonfinite``: what a NaN or ±inf reward at run time does: ``"clip"`` replaces NaN by 0 and
    ±inf by ±``nonfinite_bound`` and counts it in ``nonfinite_count``; ``"raise"`` fails the program.
    At trial a non-finite reward always rejects. ``parallel_rows``/``parallel_min_s``: a batch that
    needs per-row evaluation is split over ``workers`` processes (None: every CPU available) when it
    has more rows than ``parallel_rows`` and per-row evaluation is estimated (from timed calls on a
    few rows) to take at least ``parallel_min_s`` seconds; below that, starting workers and
    sharing the batch with them costs more than it saves.
    """

    timeout_s: float = 5.0
    memory_mb: int = 2048
    nonfinite: str = "clip"
    nonfinite_bound: float = 0.0
    trial_samples: int = 32
    sample_seed: int = 0
    parallel_rows: int = 20_000
    parallel_min_s: float = 1.0
    workers: int | None = None

    def __post_init__(self) -> None:
        if self.nonfinite not in NONFINITE_POLICIES:
            raise ValueError(f"nonfinite must be one of {NONFINITE_POLICIES}, got {self.nonfinite!r}")
        if not (self.timeout_s > 0 and self.memory_mb > 0 and self.trial_samples > 0):
            raise ValueError("timeout_s, memory_mb and trial_samples must be positive")
        if not math.isfinite(self.nonfinite_bound):
            raise ValueError("nonfinite_bound must be a finite number")


@dataclass
class _Stats:
    nonfinite: int = 0
    bad_components: int = 0
    warned: set[str] = field(default_factory=set)


class RewardProgram:
    """A validated, trial-run reward program.

    Attributes: ``source`` (the extracted code), ``arg_names`` (as the program spells them),
    ``input_keys`` (the task inputs they bind to), ``component_names`` (known after the trial, or
    after the first call when built with ``trial=False``), ``dropped_components`` (non-numeric
    ones, ignored), ``nonfinite_count``, ``trial`` (the :class:`TrialReport`, or None), and
    ``last_relabel_mode`` (how the last :meth:`relabel` ran: ``batched-leading``,
    ``batched-trailing``, ``per-row`` or ``per-row-parallel``).
    """

    def __init__(
        self,
        source: str,
        task_name: str,
        arg_names: tuple[str, ...],
        input_keys: tuple[str, ...],
        input_shapes: Mapping[str, tuple[int, ...]],
        config: RewardConfig,
        trial: TrialReport | None = None,
        compiled: CompiledProgram | None = None,
    ) -> None:
        self.source = source
        self.task_name = task_name
        self.arg_names = arg_names
        self.input_keys = input_keys
        self.input_shapes = dict(input_shapes)
        self.config = config
        self.trial = trial
        self._compiled = compiled if compiled is not None else compile_program(source)
        self._names: list[str] = list(trial.component_names) if trial else []
        self._dropped = frozenset(trial.dropped) if trial else frozenset()
        self._layout: str | None = trial.layout if trial else None  # "none" once known not to vectorise
        self._stats = _Stats()
        self._row_cost_s: float | None = None  # measured seconds per per-row call
        self.last_relabel_mode: str | None = None

    # ------------------------------------------------------------------------------- building

    @classmethod
    def from_source(
        cls,
        text: str,
        task: "TaskSpec",
        *,
        trial: bool = True,
        sample_inputs: Mapping[str, np.ndarray] | None = None,
        timeout_s: float = 5.0,
        memory_mb: int = 2048,
        nonfinite: str = "clip",
        nonfinite_bound: float = 0.0,
        config: RewardConfig | None = None,
    ) -> "RewardProgram":
        """Extract, validate, trial-run (in a child process) and compile a reward program.

        ``text`` may be a raw LLM reply or a ``.py`` file's contents. ``sample_inputs`` replaces the
        sampled trial states (arrays with a leading state axis). ``config``, when given, replaces
        the individual limit arguments. Raises :class:`RewardError` at the first failing stage.
        """
        if config is None:
            config = RewardConfig(
                timeout_s=timeout_s, memory_mb=memory_mb, nonfinite=nonfinite, nonfinite_bound=nonfinite_bound
            )
        source = extract_source(text)
        arg_names = validate_source(source, task)
        binding = bind_arguments(arg_names, task.reward_input_names)
        shapes = {s.name: tuple(s.shape) for s in task.reward_inputs}
        report = None
        if trial:
            if sample_inputs is None:
                sample_inputs = sample_reward_inputs(task, config.trial_samples, config.sample_seed)
            columns = [_column(sample_inputs, k, shapes[k]) for k in binding.input_keys]
            report = run_trial(source, columns, timeout_s=config.timeout_s, memory_mb=config.memory_mb)
            for name in report.dropped:
                log.warning("reward component %r is not numeric; it is ignored", name)
        return cls(source, task.name, binding.arg_names, binding.input_keys, shapes, config, trial=report)

    def with_config(self, **changes: Any) -> "RewardProgram":
        """The same accepted program with other limits or policies (no new trial)."""
        return RewardProgram(
            self.source, self.task_name, self.arg_names, self.input_keys, self.input_shapes,
            replace(self.config, **changes), trial=self.trial, compiled=self._compiled,
        )

    # ---------------------------------------------------------------------------- properties

    @property
    def component_names(self) -> tuple[str, ...]:
        return tuple(self._names)

    @property
    def dropped_components(self) -> tuple[str, ...]:
        return tuple(sorted(self._dropped))

    @property
    def nonfinite_count(self) -> int:
        """Run-time non-finite rewards replaced so far (per-step calls and relabels)."""
        return self._stats.nonfinite

    @property
    def vectorised(self) -> bool | None:
        """True/False once known whether batched calls work; None before the first check."""
        if self._layout in LAYOUTS:
            return True
        return False if self._layout == "none" else None

    def summary(self) -> dict[str, Any]:
        """JSON-ready description for run directories and ``forge reward check --json``."""
        return {
            "task": self.task_name,
            "arg_names": list(self.arg_names),
            "input_keys": list(self.input_keys),
            "component_names": list(self._names),
            "dropped_components": list(self.dropped_components),
            "nonfinite_count": self.nonfinite_count,
            "vectorised": self.vectorised,
        }

    def __repr__(self) -> str:
        return f"RewardProgram(task={self.task_name!r}, args={self.arg_names}, components={self.component_names})"

    def __reduce__(self):  # picklable for process pools and Ray: the source travels, not the function
        return (_rebuild, (self.source, self.task_name, self.arg_names, self.input_keys, self.input_shapes,
                           self.config, self.trial))

    # ------------------------------------------------------------------------------- one step

    def __call__(self, inputs: Mapping[str, Any]) -> tuple[float, dict[str, float]]:
        """Reward and components of one step. ``inputs`` may hold more keys than the program takes."""
        args = [_step_value(inputs, k) for k in self.input_keys]
        with np.errstate(all="ignore"):
            try:
                out = self._compiled.fn(*args)
            except Exception as exc:
                raise user_error(exc, self._compiled.filename, "compute_reward failed", stage="runtime") from None
        raw_reward, raw_comps = split_output(out, stage="runtime")
        reward = reward_number(raw_reward, stage="runtime")
        if not math.isfinite(reward):
            reward = self._nonfinite_scalar(reward)
        comps, bad = component_numbers(raw_comps, self._dropped)
        if bad:
            self._note_bad(bad, len(bad))
        bound = self.config.nonfinite_bound
        for name in comps:
            if not math.isfinite(comps[name]):
                comps[name] = clean_scalar(comps[name], bound)
            if name not in self._names:
                self._names.append(name)
        for name in self._names:
            comps.setdefault(name, 0.0)
        return reward, comps

    def _nonfinite_scalar(self, reward: float) -> float:
        if self.config.nonfinite == "raise":
            raise RewardError(f"compute_reward returned a non-finite reward ({reward})", stage="runtime")
        self._stats.nonfinite += 1
        return clean_scalar(reward, self.config.nonfinite_bound)

    def _note_bad(self, names: list[str], count: int) -> None:
        self._stats.bad_components += count
        for name in names:
            if name not in self._stats.warned:
                self._stats.warned.add(name)
                log.warning("reward component %s returned a non-numeric value; such values count as 0", name)

    # -------------------------------------------------------------------------------- relabel

    def relabel(
        self, batch: Mapping[str, np.ndarray], *, workers: int | None = None
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Rewards (float32, ``(N,)``) and components (float32, ``(N,)`` each) for a whole batch.

        Tries one vectorised call first (checked against per-row calls), else evaluates per row,
        in worker processes when the batch has more than ``config.parallel_rows`` rows.
        ``workers`` overrides ``config.workers``.
        """
        arrays = [self._batch_array(batch, k) for k in self.input_keys]
        n = len(arrays[0]) if arrays else 0
        for k, a in zip(self.input_keys, arrays):
            if len(a) != n:
                raise ValueError(f"batch arrays differ in length: {self.input_keys[0]} has {n} rows, {k} has {len(a)}")
        if n == 0:
            return np.zeros(0, np.float32), {k: np.zeros(0, np.float32) for k in self._names}
        with np.errstate(all="ignore"):
            out = self._relabel_batched(arrays, n)
            if out is not None:
                rewards, comps = out.rewards, out.components
            else:
                rows = self._relabel_rows(arrays, n, workers)
                rewards, comps = rows.rewards, rows.components
                if rows.bad_component_values:
                    self._note_bad(["(relabel)"], rows.bad_component_values)
        return self._finish(rewards, comps, n)

    def _batch_array(self, batch: Mapping[str, np.ndarray], key: str) -> np.ndarray:
        if key not in batch:
            raise KeyError(f"the batch has no {key!r} array, which compute_reward reads; it has {sorted(batch)}")
        a = np.asarray(batch[key])
        shape = self.input_shapes.get(key)
        if shape is not None and a.shape[1:] != shape:
            raise ValueError(f"batch array {key!r} has shape {a.shape}; expected {_rows_shape('N', shape)}")
        return readonly(a)

    def _relabel_batched(self, arrays: list[np.ndarray], n: int) -> BatchOutput | None:
        if self._layout == "none":
            return None
        fn = self._compiled.fn
        order = list(layouts_for(arrays))
        if self._layout in order:  # known to work (or hinted by the trial): try it first
            order.remove(self._layout)
            order.insert(0, self._layout)
        probe = spread(n, PROBE_ROWS)
        probe_arrays = [readonly(a[probe]) for a in arrays]
        ref = self._timed_rows(probe_arrays, probe)
        for layout in order:
            out = call_batched(fn, probe_arrays, len(probe), layout, self._dropped)
            if out is None or not agrees(out, np.arange(len(probe)), ref.rewards, ref.components):
                continue
            if len(probe) < n:
                out = call_batched(fn, arrays, n, layout, self._dropped)
                if out is None:
                    continue
                check = np.sort(np.random.default_rng(n).choice(n, size=min(n, CHECK_ROWS), replace=False))
                ref2 = self._rows([readonly(a[check]) for a in arrays], row_ids=check)
                if not agrees(out, check, ref2.rewards, ref2.components):
                    continue
            self._layout = layout
            self.last_relabel_mode = f"batched-{layout}"
            return out
        self._layout = "none"
        return None

    def _rows(self, arrays: list[np.ndarray], row_ids: Any = None) -> RowsResult:
        return evaluate_rows(
            self._compiled.fn,
            row_lists(arrays),
            filename=self._compiled.filename,
            names=self._names,
            skip=self._dropped,
            row_ids=None if row_ids is None else [int(i) for i in row_ids],
        )

    def _timed_rows(self, arrays: list[np.ndarray], row_ids: np.ndarray) -> RowsResult:
        start = time.perf_counter()
        result = self._rows(arrays, row_ids=row_ids)
        self._row_cost_s = (time.perf_counter() - start) / max(1, len(row_ids))
        return result

    def _relabel_rows(self, arrays: list[np.ndarray], n: int, workers: int | None) -> RowsResult:
        count = workers if workers is not None else (self.config.workers or default_workers())
        if n > self.config.parallel_rows and count > 1 and self._row_cost_s is None:
            probe = spread(n, PROBE_ROWS)
            self._timed_rows([readonly(a[probe]) for a in arrays], probe)
        estimate = (self._row_cost_s or 0.0) * n
        if n > self.config.parallel_rows and count > 1 and estimate >= self.config.parallel_min_s:
            self.last_relabel_mode = "per-row-parallel"
            return evaluate_rows_parallel(
                self.source, arrays, workers=count, memory_mb=self.config.memory_mb,
                names=self._names, skip=self._dropped,
            )
        self.last_relabel_mode = "per-row"
        return self._rows(arrays)

    def _finish(
        self, rewards: np.ndarray, comps: Mapping[str, np.ndarray], n: int
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        rewards = np.array(rewards, dtype=np.float64)
        bad = ~np.isfinite(rewards)
        if bad.any():
            if self.config.nonfinite == "raise":
                first = int(np.flatnonzero(bad)[0])
                raise RewardError(
                    f"compute_reward returned {int(bad.sum())} non-finite rewards (the first on row {first})",
                    stage="runtime",
                )
            self._stats.nonfinite += clean_nonfinite(rewards, self.config.nonfinite_bound)
        for name in comps:
            if name not in self._names and name not in self._dropped:
                self._names.append(name)
        out: dict[str, np.ndarray] = {}
        for name in self._names:
            values = np.array(comps[name], dtype=np.float64) if name in comps else np.zeros(n)
            clean_nonfinite(values, self.config.nonfinite_bound)
            out[name] = values.astype(np.float32)
        return rewards.astype(np.float32), out


def _rebuild(source, task_name, arg_names, input_keys, input_shapes, config, trial) -> RewardProgram:
    return RewardProgram(source, task_name, arg_names, input_keys, input_shapes, config, trial=trial)


def _column(inputs: Mapping[str, np.ndarray], key: str, shape: tuple[int, ...]) -> np.ndarray:
    if key not in inputs:
        raise KeyError(f"sample_inputs has no {key!r} array, which compute_reward reads; it has {sorted(inputs)}")
    arr = np.asarray(inputs[key])
    if arr.ndim == len(shape):  # one state given without the leading axis
        arr = arr[None]
    if arr.shape[1:] != shape or len(arr) == 0:
        raise ValueError(f"sample_inputs[{key!r}] has shape {arr.shape}; expected {_rows_shape('n', shape)}")
    return arr


def _rows_shape(lead: str, shape: tuple[int, ...]) -> str:
    return "(" + ", ".join([lead, *map(str, shape)]) + ("," if not shape else "") + ")"


def _step_value(inputs: Mapping[str, Any], key: str) -> Any:
    try:
        value = inputs[key]
    except KeyError:
        raise KeyError(f"the step inputs have no {key!r}, which compute_reward reads; they have {sorted(inputs)}") from None
    if type(value) is not np.ndarray:
        value = np.asarray(value)
    if value.ndim == 0:
        return value[()]
    if value.flags.writeable:
        value = value.view()
        value.flags.writeable = False
    return value
