"""Reward programs: untrusted code from an LLM, made safe to run and fast to relabel with.

Pipeline (docs/rewards.md): :func:`extract_source` finds ``compute_reward`` in a raw reply,
:func:`validate_source` checks its syntax tree against allow-lists, :class:`RewardProgram`
trial-runs it in a limited child process on :func:`sample_reward_inputs` states and then serves
per-step calls and batched relabeling. :class:`ComponentTracker` and
:func:`format_component_stats` turn the program's components into statistics for the next prompt.

Importing this package loads only NumPy and the standard library (no gymnasium, no torch), so the
sandbox's child processes start fast.
"""

from forge.rewards.errors import STAGES, RewardError
from forge.rewards.extract import extract_source
from forge.rewards.program import RewardConfig, RewardProgram
from forge.rewards.sampling import sample_reward_inputs
from forge.rewards.stats import ComponentTracker, format_component_stats
from forge.rewards.trial import TrialReport
from forge.rewards.validate import validate_source

__all__ = [
    "STAGES",
    "ComponentTracker",
    "RewardConfig",
    "RewardError",
    "RewardProgram",
    "TrialReport",
    "extract_source",
    "format_component_stats",
    "sample_reward_inputs",
    "validate_source",
]
