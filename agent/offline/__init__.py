"""Offline work over recorded raw logs: loading, `tam process`, `tam dump`."""
