"""agent/rawlog."""
