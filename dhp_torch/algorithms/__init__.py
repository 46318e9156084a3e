"""Controllers and ADP algorithms: one module per family sharing :mod:`.base`'s interface."""
