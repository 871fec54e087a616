"""``forge propose``: ask a designer for rewards and write them out, without training anything.

This is how a user looks at the prompts and at what the LLM (or the offline operator) answers
before spending hours on a run, and how a prompt edit is tried out. With no ``--parent`` it asks
for generation-0 rewards; with one parent it mutates it; with two or more it crosses them over.
"""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from forge.errors import ForgeError


def register(app: typer.Typer) -> None:
    app.command("propose")(propose_command)


def propose_command(
    task: str = typer.Option(..., "--task", "-t", help="Task name (see `forge tasks`)."),
    designer: str = typer.Option(
        "auto", "--designer", "-d",
        help="llm, mutate, or auto (the LLM when FORGE_LLM_BASE_URL is set, else mutate).",
    ),
    n: int = typer.Option(4, "-n", "--num", min=1, help="How many proposals to make."),
    parent: Optional[List[Path]] = typer.Option(
        None, "--parent", "-p", help="Reward file to mutate (once) or cross over (twice or more)."
    ),
    out_dir: Path = typer.Option(Path("proposals"), "--out", "-o", help="Folder to write the proposals into."),
    seed: int = typer.Option(0, "--seed", help="Seed of the offline operator and of the LLM requests."),
    no_fitness: bool = typer.Option(False, "--no-fitness", help="Keep fitness values out of the prompts."),
    base_url: Optional[str] = typer.Option(None, "--base-url", help="LLM endpoint (default: FORGE_LLM_BASE_URL)."),
    model: Optional[str] = typer.Option(None, "--model", help="LLM model name (default: FORGE_LLM_MODEL, else the server's first)."),
    temperature: Optional[float] = typer.Option(None, "--temperature", help="LLM sampling temperature (default 1.0)."),
    max_in_flight: Optional[int] = typer.Option(None, "--max-in-flight", help="LLM requests at once (default 4)."),
    cache: Optional[Path] = typer.Option(
        None, "--cache", help="LLM reply cache folder (default: OUT/llm-cache, so a rerun asks nothing twice)."
    ),
    no_trial: bool = typer.Option(False, "--no-trial", help="Validate only; skip the trial run on sampled states."),
) -> None:
    """Write N reward proposals (code, prompt, raw reply, rationale) for a task into --out."""
    from forge.cli.console import console, guard, out

    result = guard(lambda: _propose(
        task, designer, n, list(parent or []), out_dir, seed, no_fitness, base_url, model, temperature,
        max_in_flight, cache, no_trial,
    ))
    proposals, usage, folder = result
    ok = [p for p in proposals if p.ok]
    for i, p in enumerate(proposals):
        mark = "[green]ok[/]" if p.ok else "[red]failed[/]"
        detail = p.rationale.splitlines()[0][:100] if p.ok and p.rationale else (p.error or "")
        out.print(f"{i:02d} {p.operator:9s} {mark} repairs={p.repair_attempts} {detail}", highlight=False, markup=True)
    if usage.get("requests") or usage.get("cache_hits"):
        out.print(
            f"LLM: {usage['requests']} requests, {usage['cache_hits']} cached, "
            f"{usage['prompt_tokens']} prompt + {usage['completion_tokens']} completion tokens, "
            f"{usage['latency_s']:.1f} s",
            highlight=False,
        )
    out.print(f"wrote {len(proposals)} proposals ({len(ok)} usable) to {folder}", highlight=False)
    if not ok:
        console.print("[bold red]error:[/] every proposal failed; see the error lines above and the files in " + str(folder))
        raise typer.Exit(1)


def _propose(
    task_name: str, designer_name: str, n: int, parents: list[Path], out_dir: Path, seed: int, no_fitness: bool,
    base_url: str | None, model: str | None, temperature: float | None, max_in_flight: int | None,
    cache: Path | None, no_trial: bool,
):
    from forge.designers.base import ParentInfo
    from forge.designers.factory import make_designer
    from forge.designers.llm_config import LLMConfig
    from forge.tasks import get_task

    task = get_task(task_name)
    if out_dir.exists() and not out_dir.is_dir():
        raise ForgeError(f"--out {out_dir} is a file; pass a folder for the proposals")
    if designer_name not in ("auto", "llm", "mutate"):
        raise ForgeError(f"forge propose takes --designer llm, mutate or auto, not {designer_name!r}")
    infos = [ParentInfo(id=path.stem, source=_read_parent(path)) for path in parents]
    llm = LLMConfig.from_env(
        base_url=base_url, model=model, temperature=temperature, max_in_flight=max_in_flight,
        cache_dir=cache if cache is not None else out_dir / "llm-cache", no_fitness=no_fitness,
        trial=not no_trial,
    )
    designer = make_designer(designer_name, llm=llm, no_fitness=no_fitness, trial=not no_trial)
    if not infos:
        proposals = designer.initial(task, n, seed)
    elif len(infos) == 1:
        proposals = designer.mutate(task, infos[0], n, seed)
    else:
        proposals = designer.crossover(task, infos, n, seed)
    write_proposals(out_dir, proposals, designer=designer.name, task=task.name, seed=seed)
    return proposals, designer.usage.to_dict(), out_dir


def _read_parent(path: Path) -> str:
    if not path.is_file():
        raise ForgeError(f"parent file {path} does not exist; pass a reward .py file or a saved LLM reply")
    text = path.read_text(encoding="utf-8")
    try:
        from forge.rewards import extract_source

        return extract_source(text)
    except ImportError:  # pragma: no cover - the reward package is part of every build
        return text
    except ForgeError as exc:
        raise ForgeError(f"parent file {path} holds no usable compute_reward: {exc}") from None


def write_proposals(folder: Path, proposals, *, designer: str, task: str, seed: int) -> None:
    """One subfolder per proposal plus an index, every file written atomically."""
    from forge.designers.prompts import prompt_text
    from forge.io import atomic_write_json, atomic_write_text

    index = []
    for i, p in enumerate(proposals):
        sub = folder / f"{i:02d}"
        if p.ok:
            atomic_write_text(sub / "reward.py", p.source if p.source.endswith("\n") else p.source + "\n")
        if p.messages:
            atomic_write_json(sub / "prompt.json", p.messages)
            atomic_write_text(sub / "prompt.txt", prompt_text(p.messages))
        if p.response:
            atomic_write_text(sub / "response.txt", p.response)
        atomic_write_text(sub / "rationale.txt", (p.rationale or "") + "\n")
        record = p.to_dict()
        record.pop("messages", None)
        record.pop("source", None)
        record.pop("response", None)
        atomic_write_json(sub / "proposal.json", record)
        index.append({"folder": sub.name, "ok": p.ok, "operator": p.operator, "error": p.error,
                      "repair_attempts": p.repair_attempts})
    atomic_write_json(folder / "proposals.json", {"task": task, "designer": designer, "seed": seed, "proposals": index})
