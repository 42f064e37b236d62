"""Device drivers for the drone's sensors (serial protocols, reconnects, health)."""
