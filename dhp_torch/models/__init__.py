"""The networks and their fits: Levenberg–Marquardt, the model ensemble, the identification of the model and
of the delay."""
