"""TensorBoard event files in the run directory: readable by TensorBoard, one per individual and per
generation, holding the numbers the run directory already has."""

from __future__ import annotations

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from forge.evolution.store import RunStore
from forge.evolution.tensorboard_log import candidate_scalars, generation_scalars



def scalars(folder) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(folder))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_run_writes_fitness_per_generation_and_per_individual(finished_run):
    out = finished_run
    store = RunStore(out.run_dir)
    tb = out.run_dir / "tensorboard"
    gens = store.read_generations()
    evo = scalars(tb / "evolution")
    assert [s for s, _ in evo["fitness/best_so_far"]] == [g["generation"] for g in gens]
    for (_, value), g in zip(evo["fitness/best_so_far"], gens):
        assert abs(value - g["best_so_far"]) < 1e-6
    steps = [s for s, _ in evo["fitness/best_so_far_vs_env_steps"]]
    assert steps == sorted(steps) and steps[-1] == out.costs["candidate_env_steps"]
    assert len(list((tb / "evolution").glob("events.out.tfevents.*"))) == len(gens)
    for ident in store.finished_ids():
        r = store.read_result(ident)
        if r["error"] is None:
            (step, value), = scalars(tb / ident)["fitness"]
            assert step == r["env_steps"] and abs(value - r["fitness"]) < 1e-6
    assert not list(tb.rglob(".tb-*")), "temporary folders are cleaned up"


def test_learner_metrics_become_tagged_scalars():
    forge_sf = {
        "curve": [{"env_steps": 1000, "psi_loss": 2.0, "residual_loss": 0.5, "actor_loss": -1.0, "q_td_error": 0.1,
                   "steps_per_s": None}],
        "episodes": [{"env_steps": 1000, "return": 12.5, "length": 1000}],
        "skill_fits": [{"env_steps": 0, "r2": 0.4, "z_norm": 1.5, "bias": 0.0, "rows": 10, "task_rows": 4,
                        "r2_task_states": -0.5, "r2_task_fit": None}],  # no fit on the task's rows alone
    }
    got = {(tag, step): value for tag, value, step in candidate_scalars(forge_sf, 3.0, 5000)}
    assert got == {("loss/psi", 1000): 2.0, ("loss/residual", 1000): 0.5, ("loss/actor", 1000): -1.0,
                   ("loss/q_td_error", 1000): 0.1, ("episode/return", 1000): 12.5, ("skill/r2", 0): 0.4,
                   ("skill/z_norm", 0): 1.5, ("skill/bias", 0): 0.0, ("skill/r2_task_states", 0): -0.5,
                   ("fitness", 5000): 3.0}
    sac = {"chunks": [{"env_steps": 5000, "mean_episode_return": -3.0, "actor_loss": 4.0, "critic_loss": 0.2,
                       "ent_coef": 0.1, "episodes": 5}]}
    assert {t for t, _, _ in candidate_scalars(sac, None, 5000)} == {
        "episode/mean_return", "loss/actor", "loss/critic", "sac/ent_coef"}
    assert generation_scalars({"generation": 2, "best": 1.0, "mean": None, "best_so_far": 1.5}, 900) == [
        ("fitness/best", 1.0, 2), ("fitness/best_so_far", 1.5, 2), ("fitness/best_so_far_vs_env_steps", 1.5, 900)]
