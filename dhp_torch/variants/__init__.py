"""Research variants beside the core: the phase-aware controllers (a clock) and the dual-mode law with its
terminal set."""
