"""Experiments: grids of methods × variants × seeds over ordinary runs, aggregated with rliable.

See docs/experiments.md. ``spec`` describes a grid, ``runner`` runs and resumes it cell by cell,
``results`` reads the cells' numbers back, ``stats`` turns score arrays into IQMs, intervals,
performance profiles and probabilities of improvement.
"""

from forge.experiment.runner import ExperimentIncomplete, ExperimentStore, cell_states, resume_experiment, run_experiment
from forge.experiment.spec import Cell, ExperimentSpec

__all__ = ["Cell", "ExperimentIncomplete", "ExperimentSpec", "ExperimentStore", "cell_states", "resume_experiment",
           "run_experiment"]
