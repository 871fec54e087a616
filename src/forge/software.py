"""What software made a result: FORGE's version, its libraries', and the source commit when FORGE runs
from a git checkout.

Priors, runs, calibrations and learning curves record this, and a resume compares it with the software
that continues the work: a run resumed under other code keeps what it has and goes on, but the children
trained after the change may not be the ones the first code would have trained, and a table that mixes
them should say so (docs/reproduce.md).
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path
from typing import Any, Mapping

LIBRARIES = (("forge", "forge-rl"), ("torch", "torch"), ("gymnasium", "gymnasium"), ("mujoco", "mujoco"),
             ("ray", "ray"), ("stable-baselines3", "stable-baselines3"), ("sb3-contrib", "sb3-contrib"),
             ("colorednoise", "colorednoise"))
"""(name in the record, distribution): the libraries whose code computes a result. sb3-contrib trains the
CrossQ baseline and colorednoise draws the coloured action noise; a name a record lacks (one written
before it was added) is not a change (:func:`software_changes` compares the recorded names only)."""
GIT_TIMEOUT_S = 5.0


def versions() -> dict[str, str]:
    """FORGE's version and those of the libraries a result depends on (for bug reports and papers)."""
    from importlib import metadata

    out: dict[str, str] = {}
    for name, dist in LIBRARIES:
        try:
            out[name] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    out["python"] = sys.version.split()[0]
    return out


def source_commit(path: str | Path | None = None) -> dict[str, Any] | None:
    """``{"commit": sha, "dirty": bool}`` of the git checkout that tracks the files under ``path`` (default:
    this package), or None where git is missing or does not track them: an installed wheel, even one in
    a virtualenv inside some other project's checkout, has no commit to report. With changes that are
    not committed (edited or deleted tracked files, new files git does not ignore) it adds
    ``edits_sha256``, a digest of those files' paths and contents, so two records of the same edited code
    compare equal and of differently edited code do not; it reads the files itself, so no git setting
    (diff prefixes, colours, hash lengths) changes it. ``dirty`` is None where git could not tell."""
    where = Path(path).resolve() if path is not None else Path(__file__).resolve().parent

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True,
                                  timeout=GIT_TIMEOUT_S, check=False)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout if done.returncode == 0 else None

    commit, top, tracked = git("rev-parse", "HEAD"), git("rev-parse", "--show-toplevel"), git("ls-files", "-z", "--", ".")
    if not commit or not top or not tracked:
        return None
    changed = git("diff", "HEAD", "--name-only", "--no-renames", "-z", "--", ".")  # paths from the checkout's top
    new = git("ls-files", "--others", "--exclude-standard", "-z", "--full-name", "--", ".")
    if changed is None or new is None:
        return {"commit": commit.strip(), "dirty": None}
    paths = sorted({p for p in (changed + new).split("\0") if p})
    if not paths:
        return {"commit": commit.strip(), "dirty": False}
    return {"commit": commit.strip(), "dirty": True, "edits_sha256": edits_digest(Path(top.strip()), paths)}


def edits_digest(top: Path, paths: list[str]) -> str:
    """sha256 over each path and its content's sha256 (``deleted`` for a file that is gone)."""
    h = hashlib.sha256()
    for rel in paths:
        file = top / rel
        content = hashlib.sha256(file.read_bytes()).hexdigest() if file.is_file() else "deleted"
        h.update(f"{rel}\0{content}\n".encode())
    return h.hexdigest()


def software() -> dict[str, Any]:
    """:func:`versions`, with ``source`` (:func:`source_commit`) when FORGE runs from a checkout."""
    out: dict[str, Any] = dict(versions())
    source = source_commit()
    if source is not None:
        out["source"] = source
    return out


def describe_source(source: Mapping[str, Any] | None) -> str:
    """A source record in words: its commit, abbreviated, and its uncommitted edits' digest if any."""
    if not source:
        return "no git checkout"
    commit = str(source.get("commit", "?"))[:10]
    if source.get("dirty") is None:
        return f"{commit} (uncommitted changes unknown)"
    return commit + (f" with uncommitted changes {str(source.get('edits_sha256', ''))[:8]}" if source["dirty"] else "")


def software_text(record: Mapping[str, Any] | None) -> str:
    """A record in a few words, for a report or ``forge coverage``: FORGE, torch and mujoco, and the source."""
    if not record:
        return "not recorded (made before results recorded their software)"
    libraries = ", ".join(f"{k} {record[k]}" for k in ("forge", "torch", "mujoco") if k in record)
    source = record.get("source")
    return libraries + (f" (source {describe_source(source)})" if source else "")


def software_changes(recorded: Mapping[str, Any] | None, now: Mapping[str, Any]) -> list[str]:
    """What differs between the software a result recorded and ``now``, one ``"name: before -> now"`` line
    each; empty when nothing was recorded (results made before this was kept) or nothing differs. The
    source differs when its commit, or its uncommitted changes (their digest), do; it is compared only
    where both records have one (a Ray worker shipped the package without its checkout, a wheel)."""
    if not recorded:
        return []
    out = [f"{name}: {recorded[name]} -> {now.get(name, 'not installed')}"
           for name in recorded if name != "source" and recorded[name] != now.get(name)]
    before, after = recorded.get("source"), now.get("source")
    if before and after and before != after:
        out.append(f"source: {describe_source(before)} -> {describe_source(after)}")
    return out


def rows_made_otherwise(rows: list[Mapping[str, Any]], now: Mapping[str, Any]) -> tuple[int, list[str]]:
    """How many finished rows of a study (each with its ``software``) were made under other software than
    ``now``, and the changes of the first of them: what a resume tells before it puts new rows beside
    them. Rows that recorded nothing are not counted."""
    changed = [c for c in (software_changes(row.get("software"), now) for row in rows) if c]
    return len(changed), (changed[0] if changed else [])
