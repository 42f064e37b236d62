"""The ground station's zero-angle calibration (issue #7): API routes and the page.

``calibration_extension(app)`` adds ``GET``/``PUT /api/drones/{id}/calibration``, the preview and
estimate routes, and ``GET /calibration`` (``web/calibration.html``); ``app.state.calibration``
is the :class:`CalibrationService` they call.
"""

from __future__ import annotations

from fastapi import FastAPI

from server.calibration.service import CalibrationService, check_zero_angle, speed_m_s


def calibration_extension(app: FastAPI) -> None:
    """Install the calibration service and its routes on ``app``."""
    from server.routes import calibration

    app.state.calibration = CalibrationService(app)
    app.include_router(calibration.router)


__all__ = ["CalibrationService", "calibration_extension", "check_zero_angle", "speed_m_s"]
