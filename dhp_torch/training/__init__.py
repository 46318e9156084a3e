"""The loop of Algorithm 1: the trainer, its fit step, members, observers, the change criterion, the
verification on the model and the start V_0."""
