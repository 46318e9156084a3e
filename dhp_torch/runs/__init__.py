"""What a run folder holds and how it is found again: checkpoints, the training cache, resume."""
