"""agent/evaluation."""
