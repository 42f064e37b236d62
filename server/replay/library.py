"""Flight id → log file, through the flight library (``app.state.flights.path_of``) when the
server has one, else the same rule by hand: ``<data_dir>/flights/<id>.mcap`` for a plain id."""

from __future__ import annotations

import re
from pathlib import Path

from fastapi import FastAPI

FLIGHT_ID = re.compile(r"^[A-Za-z0-9_-]{1,80}$")
FLIGHTS_DIR = "flights"


class UnknownFlight(LookupError):
    """No flight of that id (or not a plain id)."""


def flight_path(app: FastAPI, flight_id: str) -> Path:
    """The log of ``flight_id``; ``LookupError`` for an unknown or non-plain id."""
    library = getattr(app.state, "flights", None)
    if library is not None:
        path: Path = library.path_of(flight_id)
        return path
    if not FLIGHT_ID.fullmatch(flight_id):
        raise UnknownFlight(f"no flight {flight_id!r}")
    path = Path(app.state.settings.data_dir) / FLIGHTS_DIR / f"{flight_id}.mcap"
    if not path.is_file():
        raise UnknownFlight(f"no flight {flight_id!r}")
    return path
