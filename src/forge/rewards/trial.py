"""The trial: run a validated program on real sample states in a child process, under limits.

Static checks cannot catch an infinite loop, a 50 GB allocation, a recursion bomb or a division by
zero on the first real state. So before a program is accepted it runs in a separate process with
an address-space cap and a wall-clock limit, on states sampled from the task's own environment.
Whatever it does there (hang, exhaust memory, crash the interpreter) costs that child only; the
parent reads back a small JSON message, never a pickle, so nothing the program controls is
unpickled on our side.

The trial also records, for the caller's convenience, the program's components on the samples and
whether it vectorises (see :mod:`forge.rewards.vector`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from forge.rewards.errors import RewardError
from forge.rewards.limits import apply_limits, hidden_main, process_context
from forge.rewards.outputs import component_numbers, reward_number, split_output
from forge.rewards.rows import row_lists
from forge.rewards.sandbox import compile_program, user_error
from forge.rewards.vector import agrees, call_batched, layouts_for, readonly

STARTUP_TIMEOUT_S = 60.0
"""How long a child may take to start before reward code runs (a loaded machine can be slow);
the program's own time limit starts only once the child reports in."""
MAX_REPLY_BYTES = 8 * 1024 * 1024


@dataclass(frozen=True)
class TrialReport:
    """What the trial learned about an accepted program."""

    rewards: tuple[float, ...]
    components: dict[str, tuple[float, ...]]
    component_names: tuple[str, ...]
    dropped: tuple[str, ...]
    """Components returned with non-numeric values; they are ignored from now on."""
    layout: str | None
    """The vectorised layout that matched per-row values on the samples, or None."""
    elapsed_s: float


def run_trial(source: str, columns: Sequence[np.ndarray], *, timeout_s: float = 5.0, memory_mb: int = 2048) -> TrialReport:
    """Run ``source`` on the sample rows ``columns`` (one array per argument, leading axis = state).

    Raises :class:`RewardError` (stage ``trial``) when the program fails, returns malformed or
    non-finite results, exceeds ``timeout_s`` or ``memory_mb``, or kills its process.
    """
    n = int(len(columns[0])) if columns else 0
    ctx = process_context()
    recv, send = ctx.Pipe(duplex=False)
    payload = [np.ascontiguousarray(c) for c in columns]
    proc = ctx.Process(
        target=_child_main, args=(send, source, payload, float(timeout_s), int(memory_mb)), daemon=True
    )
    t0 = time.monotonic()
    with hidden_main():
        proc.start()
    send.close()
    try:
        if not recv.poll(STARTUP_TIMEOUT_S):
            raise RewardError(f"the trial process did not start within {STARTUP_TIMEOUT_S:g} s", stage="trial")
        recv.recv_bytes(MAX_REPLY_BYTES)  # "started"
        if not recv.poll(timeout_s):
            raise RewardError(
                f"compute_reward did not finish on {n} sample states within {timeout_s:g} s; "
                "remove unbounded loops and heavy computation",
                stage="trial",
            )
        reply = json.loads(recv.recv_bytes(MAX_REPLY_BYTES))
        layout = None
        if reply.get("ok"):  # the vectorisation probe is a bonus: it may not cost an accepted program
            remaining = max(0.0, timeout_s - (time.monotonic() - t0))
            try:
                if recv.poll(max(remaining, 0.5)):
                    layout = json.loads(recv.recv_bytes(MAX_REPLY_BYTES)).get("layout")
            except (EOFError, OSError, ValueError):
                layout = None
    except EOFError:
        proc.join(5)
        raise RewardError(_death_message(proc.exitcode, memory_mb), stage="trial") from None
    except OSError as exc:  # a reply larger than MAX_REPLY_BYTES
        raise RewardError(f"the trial process sent an unreadable reply ({exc})", stage="trial") from None
    finally:
        recv.close()
        if proc.is_alive():
            proc.kill()
        proc.join(5)
    if not reply.get("ok"):
        err = reply.get("error", {})
        raise RewardError(
            err.get("message", "the trial failed"),
            stage="trial",
            lineno=err.get("lineno"),
            snippet=err.get("snippet"),
            details=err.get("details", ""),
        )
    names = tuple(reply["names"])
    return TrialReport(
        rewards=tuple(float(r) for r in reply["rewards"]),
        components={k: tuple(float(v) for v in reply["components"][k]) for k in names},
        component_names=names,
        dropped=tuple(reply["dropped"]),
        layout=layout if layout in ("leading", "trailing") else None,
        elapsed_s=time.monotonic() - t0,
    )


def _death_message(exitcode: int | None, memory_mb: int) -> str:
    import signal

    if exitcode is not None and exitcode < 0:
        sig = -exitcode
        if sig == signal.SIGKILL:
            return f"the trial process was killed (likely out of memory; the limit is {memory_mb} MB)"
        if sig == getattr(signal, "SIGXCPU", -1):
            return "compute_reward used more CPU time than the trial allows"
        name = signal.Signals(sig).name if sig in signal.Signals._value2member_map_ else str(sig)
        return f"the trial process crashed with signal {name}"
    return f"the trial process exited with status {exitcode} before reporting a result"


# -------------------------------------------------------------------------------- in the child


def _child_main(conn: Any, source: str, columns: list[np.ndarray], timeout_s: float, memory_mb: int) -> None:
    """Entry point of the trial process."""
    try:
        apply_limits(memory_mb, cpu_s=timeout_s + 2.0)
        conn.send_bytes(b'{"started": true}')
        probe = None
        try:
            body, probe = _trial_body(source, columns)
            reply: dict[str, Any] = {"ok": True, **body}
        except RewardError as exc:
            reply = {"ok": False, "error": _error_dict(exc, memory_mb)}
        except BaseException as exc:  # MemoryError outside user frames, and anything unforeseen
            reply = {
                "ok": False,
                "error": {"message": f"the trial failed with {type(exc).__name__}: {exc}", "details": ""},
            }
        conn.send_bytes(json.dumps(reply).encode())
        if probe is not None:
            try:
                layout = probe()
            except Exception:
                layout = None
            conn.send_bytes(json.dumps({"layout": layout}).encode())
    finally:
        conn.close()


def _error_dict(exc: RewardError, memory_mb: int) -> dict[str, Any]:
    message = exc.message
    if "MemoryError" in message:
        message = f"{message} (reward programs may use {memory_mb} MB)"
    return {"message": message, "lineno": exc.lineno, "snippet": exc.snippet, "details": exc.details}


def _trial_body(source: str, columns: list[np.ndarray]) -> tuple[dict[str, Any], Callable[[], str | None]]:
    """Per-row results on every sample (the acceptance test), and a probe for vectorisation."""
    compiled = compile_program(source)
    fn, filename = compiled.fn, compiled.filename
    arrays = [readonly(c) for c in columns]
    rows = row_lists(arrays)
    n = len(arrays[0]) if arrays else 0
    rewards: list[float] = []
    per_row: list[dict[str, float]] = []
    dropped: list[str] = []
    np.seterr(all="ignore")  # this process only: warnings from the program would flood stderr
    for i in range(n):
        try:
            out = fn(*[col[i] for col in rows])
        except Exception as exc:
            raise user_error(exc, filename, "compute_reward failed", stage="trial", row=i) from None
        raw_reward, raw_comps = split_output(out, stage="trial", row=i)
        reward = reward_number(raw_reward, stage="trial", row=i)
        if not math.isfinite(reward):
            raise RewardError(
                f"compute_reward returned a non-finite reward ({reward}) on sample state {i}; "
                "guard divisions, logarithms and exponentials",
                stage="trial",
            )
        numbers, bad = component_numbers(raw_comps)
        dropped.extend(b for b in bad if b not in dropped)
        rewards.append(reward)
        per_row.append(numbers)
    names: list[str] = []
    for comps in per_row:
        names.extend(k for k in comps if k not in names and k not in dropped)
    components = {k: [c.get(k, 0.0) for c in per_row] for k in names}
    body = {"rewards": rewards, "components": components, "names": names, "dropped": dropped}
    return body, lambda: _find_layout(fn, arrays, n, rewards, components, set(dropped))


def _find_layout(fn, arrays, n, rewards, components, dropped) -> str | None:
    if n < 2:
        return None
    rows = np.arange(n)
    ref_r = np.asarray(rewards, dtype=np.float64)
    ref_c = {k: np.asarray(v, dtype=np.float64) for k, v in components.items()}
    for layout in layouts_for(arrays):
        out = call_batched(fn, arrays, n, layout, dropped)
        if out is not None and agrees(out, rows, ref_r, ref_c):
            return layout
    return None
