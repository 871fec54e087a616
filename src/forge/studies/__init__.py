"""Studies over a finished run (docs/experiments.md): reward replay and best-reward retraining; and over
a prior: the calibration that chooses a body's fine-tuning settings (``calibration``, docs/adapt.md).

Replay and retraining train chains of rewards taken from the run (``chains``), through the run's own
executor, and store them under ``RUN/studies/<study>/`` so they resume stage by stage. A calibration
sends its cells to an executor the same way and resumes cell by cell.
"""

from forge.studies.replay import MODES, replay, replay_chains, winning_sequence
from forge.studies.retrain import retrain_best, retrain_chains

__all__ = ["MODES", "replay", "replay_chains", "retrain_best", "retrain_chains", "winning_sequence"]
