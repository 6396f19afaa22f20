"""Input/output around training: checkpoints (orbax), metrics (jsonl + TensorBoard), MCAP, video, plots."""
