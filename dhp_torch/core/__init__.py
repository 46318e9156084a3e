"""Helpers every layer uses: constants, errors, files and paths of a run, provenance, labels."""
