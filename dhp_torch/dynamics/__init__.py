"""Delays, the state X and its window, simulation, state sources, and plants and delays from Python."""
