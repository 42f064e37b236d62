"""The operator UI: static HTML/JS/CSS served by the server, no build step, no CDN."""

from __future__ import annotations

from pathlib import Path

WEB_DIR = Path(__file__).resolve().parent
STATIC_DIR = WEB_DIR / "static"
"""``app.js``, ``style.css``: serve under ``/static/``."""
INDEX_HTML = WEB_DIR / "index.html"
"""The page served at ``GET /``."""
