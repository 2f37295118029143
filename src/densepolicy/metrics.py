"""The paper's success metric, in one place for the evaluation and the tables."""

from __future__ import annotations

import numpy as np

TOP_K = 5


def top_k_mean(rates: list[float], k: int = TOP_K) -> float:
    """DP3's SR_test_L5: the mean of the k best test-point success rates (all of them if fewer)."""
    return float(np.mean(sorted(rates, reverse=True)[:k]))
