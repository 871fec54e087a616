"""FORGE: reward-policy co-evolution on top of a task-agnostic skill prior.

The package is layered so that data flows one way: ``tasks`` -> ``rewards`` -> ``designers`` ->
``prior``/``adapt`` -> ``evolution`` -> ``report``.
"""

from forge.errors import ForgeError

__version__ = "0.1.0"
__all__ = ["ForgeError", "__version__"]
