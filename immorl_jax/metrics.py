"""The paper's metrics (section 5.1; SPEC section 7) and the statistics it reports.

- ``prediction_error``: Table 4's figure of one run, the mean over its post-warm-up proposals of
  the predictor's relative error (percent) on each new sample before training on it (SPEC 5).
- ``welch_t_test``: the two-sided Welch t-test p-value the paper reports between methods
  (``scipy.stats.ttest_ind(equal_var=False)``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy import stats


def prediction_error(error: np.ndarray, warmup: np.ndarray) -> np.ndarray:
    """Per-run mean prediction error (percent) over the post-warm-up proposals (Table 4).

    Args:
        error: (..., P) per-proposal errors in percent (``ProposalRecords.error``).
        warmup: (..., P) bool, True for warm-up proposals (not counted).

    Returns:
        (...) float64 mean error per run.
    """
    error = np.asarray(error, np.float64)
    counted = ~np.asarray(warmup, bool)
    if error.shape != counted.shape:
        raise ValueError(f"error and warmup must have the same shape, got {error.shape} and {counted.shape}")
    n = counted.sum(axis=-1)
    if np.any(n == 0):
        raise ValueError("every run needs at least one post-warm-up proposal to score")
    return np.where(counted, error, 0.0).sum(axis=-1) / n


def welch_t_test(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sided p-value of Welch's unequal-variance t-test between samples ``a`` and ``b``."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.ndim != 1 or b.ndim != 1 or a.size < 2 or b.size < 2:
        raise ValueError(f"welch_t_test needs two 1-D samples of >= 2 values, got sizes {a.size} and {b.size}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("welch_t_test samples must be finite (no NaN or inf)")
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        return 1.0 if a[0] == b[0] else 0.0  # no spread: equal samples or certainly different
    return float(stats.ttest_ind(a, b, equal_var=False).pvalue)
