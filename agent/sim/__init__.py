"""agent/sim."""
