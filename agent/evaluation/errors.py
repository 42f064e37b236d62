"""Root exception of trajectory evaluation."""

from __future__ import annotations

from shared.errors import TamError


class EvaluationError(TamError):
    """Evaluation impossible: missing/empty/malformed file, no matching stamps, too short."""
