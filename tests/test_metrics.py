"""Metrics on hand-made arrays (the definitions of README, Metrics)."""

from __future__ import annotations

import math

import numpy as np

from dhp_torch.core.metrics import cost, settling_band, settling_time, steady_state_error, summarize


def test_settling_time_is_last_exit_from_band():
    x = np.array([[1.0, -0.5], [0.5, 0.1], [0.01, 0.03], [0.01, 0.0], [0.019, 0.0], [0.0, 0.005]])
    # ‖x(2)‖∞ = 0.03 > 0.02: the band is entered for good at k = 3
    t_s = settling_time(x)
    assert t_s == 3 and type(t_s) is int  # a step, written as 3 (not 3.0) in metrics.json


def test_settling_time_uses_initial_norm_and_is_none_when_not_settled():
    x = np.array([[-4.0], [0.1], [0.07], [0.05]])  # band 0.08: inside from k = 2
    assert settling_time(x) == 2 and settling_band(x) == 0.08
    assert settling_time(np.array([[1.0], [0.0], [0.5]])) is None
    assert settling_time(np.array([[1.0], [np.nan], [0.0]])) is None
    assert settling_time(np.array([[1.0], [0.01]])) == 1
    assert settling_time(np.array([[1.0], [0.01]]) * 0.01) == 1  # the band scales with ‖x(0)‖∞
    assert settling_band(np.array([[1.0, -4.0], [9.0, 9.0]])) == 0.08  # ‖x(0)‖∞, not x_1(0) or later


def test_steady_state_error_mean_of_last_ten():
    x = np.vstack([[[2.0, 0.0]], np.zeros((5, 2)), np.full((10, 2), 0.02)])
    x[-1] = [0.0, -0.2]  # last: 0.1 of ‖x(0)‖∞ = 2
    expected = 100 * (9 * 0.01 + 0.1) / 10
    assert math.isclose(steady_state_error(x), expected, rel_tol=1e-12)


def test_cost_with_gamma_term():
    x = np.array([[1.0, 2.0], [0.5, 0.0], [9.0, 9.0]])  # x(2) is beyond the last u: not counted
    u = np.array([[1.0], [-2.0]])
    x_del = np.array([[1.0, 1.0], [0.0, 3.0]])
    Q = np.diag([1.0, 2.0])
    R = np.array([[3.0]])
    # k=0: 1 + 8 + 3 − 0.1·2 ; k=1: 0.25 + 12 − 0.1·9
    assert math.isclose(cost(x, u, x_del, Q, R, 0.1), (12 - 0.2) + (12.25 - 0.9), rel_tol=1e-12)


def test_summarize_diverged_run_has_null_metrics():
    x = np.array([[1.0], [np.nan]])
    m = summarize(x, np.zeros((1, 1)), np.zeros((1, 1)), np.eye(1), np.eye(1), 0.1, diverged=True)
    assert m["settling_time"] is None and m["cost"] is None and m["diverged"] and not m["settled"]


def test_summarize_settled_run_has_an_integer_settling_time():
    x = np.array([[1.0], [0.5], [0.01], [0.0]])
    m = summarize(x, np.zeros((3, 1)), np.zeros((3, 1)), np.eye(1), np.eye(1), 0.1, diverged=False)
    assert m["settling_time"] == 2 and type(m["settling_time"]) is int and m["settled"]
    x[-1] = 0.5  # leaves the band at the end: not settled
    m = summarize(x, np.zeros((3, 1)), np.zeros((3, 1)), np.eye(1), np.eye(1), 0.1, diverged=False)
    assert m["settling_time"] is None and not m["settled"]
