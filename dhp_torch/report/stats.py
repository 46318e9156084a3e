"""Aggregates over all runs of a cell, failures included: the interquartile mean and its bootstrap interval.

A failed run (diverged, not settled, crashed or with an unfinished training) has no usable cost; it
enters the ordering as J = +∞ rather than being dropped, so that a controller which fails often cannot
look better than one which never fails. The interquartile mean (IQM: the mean of the middle 50 % of the
sorted values, ``scipy.stats.trim_mean(x, 0.25)``, as Agarwal et al. recommend for few-seed RL results) is
then finite exactly when at most ⌊n/4⌋ runs failed; the median when fewer than half failed.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import stats

TRIM = 0.25
"""Fraction cut from each end of the sorted values: 0.25 gives the interquartile mean."""
CONFIDENCE = 0.95
RESAMPLES = 2000
"""Bootstrap resamples of the interval (percentile method, ``random_state=0``: the same report twice)."""
MIN_INTERVAL_RUNS = 3
"""Below this many runs no interval is computed: the report lists the values instead."""


def iqm(values: np.ndarray) -> float:
    """The interquartile mean of ``values`` ``(n,)`` (+∞ entries allowed); NaN for n = 0."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return float("nan")
    with np.errstate(invalid="ignore"):  # inf − inf inside trim_mean's partition, never in the result
        return float(stats.trim_mean(values, TRIM))


def iqm_interval(values: np.ndarray, seed: int = 0) -> tuple[float, float] | None:
    """The 95 % percentile-bootstrap interval of :func:`iqm`; ``None`` for fewer than 3 runs.

    The percentile method rather than BCa: BCa's jackknife acceleration is undefined as soon as one
    value is +∞ (a failed run), and with 3-10 seeds it is no more accurate. An upper end of +∞ means
    that more than a quarter of the runs failed in some resamples.
    """
    values = np.asarray(values, dtype=float)
    if values.size < MIN_INTERVAL_RUNS:
        return None
    if np.all(values == values[0]):  # every resample gives the same IQM
        return float(values[0]), float(values[0])
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # inf − inf while interpolating between two +∞
        result = stats.bootstrap(
            (values,),
            lambda x, axis: stats.trim_mean(x, TRIM, axis=axis),
            n_resamples=RESAMPLES,
            confidence_level=CONFIDENCE,
            method="percentile",
            vectorized=True,
            random_state=np.random.default_rng(seed),
        )
    low, high = (float(v) for v in (result.confidence_interval.low, result.confidence_interval.high))
    return low, (float("inf") if np.isnan(high) else high)


def median_all(values: np.ndarray) -> float:
    """The median over every run, a failed one as +∞; NaN for n = 0."""
    values = np.asarray(values, dtype=float)
    return float(np.median(values)) if values.size else float("nan")
