"""Studies over a finished run (docs/experiments.md): reward replay and best-reward retraining.

Both train chains of rewards taken from the run (``chains``), through the run's own executor, and
store them under ``RUN/studies/<study>/`` so they resume stage by stage.
"""

from forge.studies.replay import MODES, replay, replay_chains, winning_sequence
from forge.studies.retrain import retrain_best, retrain_chains

__all__ = ["MODES", "replay", "replay_chains", "retrain_best", "retrain_chains", "winning_sequence"]
