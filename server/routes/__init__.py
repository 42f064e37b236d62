"""HTTP routes of the server, one module per resource (DESIGN §8)."""
