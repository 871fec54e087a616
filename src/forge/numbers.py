"""How many decimals a fitness table prints: one rule for every task's scale."""

from __future__ import annotations

import math
from typing import Iterable


def decimals_for(values: Iterable[float]) -> int:
    """Decimals that show the table's largest mean to two significant digits, at least two and at most
    four: the cheetah's m/s read as 2.55, the humanoid's as 0.041 (two decimals would round it to 0.04
    and every spread to 0.00)."""
    largest = max((abs(v) for v in values if math.isfinite(v)), default=0.0)
    if largest == 0.0:
        return 2
    return min(4, max(2, 1 - math.floor(math.log10(largest))))
