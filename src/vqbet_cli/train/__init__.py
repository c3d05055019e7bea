"""Training: the data a stage learns from, the shared loop, checkpoints and resume."""
