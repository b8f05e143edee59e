"""The training engine: the loop, its launch from a config, checkpoints, logs, devices, DDP, preemption."""
