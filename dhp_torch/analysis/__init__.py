"""Stability, robustness and the gap to the clairvoyant bound of a trained controller; figures."""
