"""The ground-station server (FastAPI) — arrives with the live ground station issue (#4)."""
