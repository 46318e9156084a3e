# TensorBoard event files in the run directory: tensorboard --logdir outputs
enabled: true
