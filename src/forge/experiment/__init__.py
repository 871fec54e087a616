"""Experiments: grids of methods × variants × seeds over ordinary runs, aggregated with rliable.

See docs/experiments.md. ``spec`` describes a grid, ``store`` is its directory, ``runner`` runs and resumes it cell by cell
(``view`` shows it live),
``results`` reads the cells' numbers back, ``stats`` turns score arrays into IQMs, intervals,
performance profiles and probabilities of improvement.
"""

from forge.experiment.runner import ExperimentIncomplete, resume_experiment, run_experiment
from forge.experiment.store import ExperimentStore, cell_states
from forge.experiment.spec import Cell, ExperimentSpec

__all__ = ["Cell", "ExperimentIncomplete", "ExperimentSpec", "ExperimentStore", "cell_states", "resume_experiment",
           "run_experiment"]
