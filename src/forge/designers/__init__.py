"""Reward designers: they write the reward programs that evolution tries (docs/llm.md).

* :class:`LLMDesigner` asks any OpenAI-compatible endpoint, repairing rejected code and caching
  every reply on disk;
* :class:`MutationDesigner` edits reward syntax trees offline (the default with no LLM);
* :class:`ScriptedDesigner` hands out given reward files in order.

All three return :class:`Proposal` records and implement :class:`RewardDesigner`; build one by name
with :func:`make_designer`.
"""

from forge.designers.base import DesignerUnavailable, ParentInfo, Proposal, RewardDesigner, UsageCounter
from forge.designers.factory import DESIGNERS, make_designer
from forge.designers.llm import LLMDesigner
from forge.designers.llm_config import LLMConfig, LLMError
from forge.designers.offline import MutationDesigner, load_starters
from forge.designers.prompts import PromptSet, load_prompts
from forge.designers.scripted import ScriptedDesigner

__all__ = [
    "DesignerUnavailable",
    "DESIGNERS",
    "LLMConfig",
    "LLMDesigner",
    "LLMError",
    "MutationDesigner",
    "ParentInfo",
    "PromptSet",
    "Proposal",
    "RewardDesigner",
    "ScriptedDesigner",
    "UsageCounter",
    "load_prompts",
    "load_starters",
    "make_designer",
]
