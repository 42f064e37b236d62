"""TUM trajectory text format: one reader, one writer (pure text, no file I/O).

One pose per line, ``timestamp tx ty tz qx qy qz qw``, separated by single spaces: the timestamp
in absolute epoch seconds (never relative to the start), the translation in metres, the
quaternion xyzw (scalar last), the pose ``T_odom_base`` (base_link in odom). This is what the TUM
RGB-D benchmark tools and ``evo`` read. Lines starting with ``#`` and blank lines are skipped.

Writing keeps the integer-nanosecond stamp exactly (``sec.nnnnnnnnn``); reading accepts any float
notation (``1.7e9`` too) and rounds to the nearest nanosecond. Quaternions are normalised on read.
"""

from __future__ import annotations

from decimal import Decimal, InvalidOperation

import numpy as np
import numpy.typing as npt

from shared import se3
from shared.errors import TamError
from shared.timeutil import NS_PER_S

TUM_COLUMNS = 8
VALUE_FORMAT = "%.9f"
"""Translation (m) and quaternion components: nanometre / 1e-9 resolution."""


class TumFormatError(TamError, ValueError):
    """A malformed TUM text; the message is one line naming the source and the line number."""


def format_tum(stamps_ns: npt.ArrayLike, T_odom_base: npt.ArrayLike) -> str:
    """TUM text (with a header comment) of poses ``(N, 4, 4)`` at int epoch-ns stamps ``(N,)``."""
    stamps = np.asarray(stamps_ns)
    if not np.issubdtype(stamps.dtype, np.integer):
        raise TypeError("format_tum takes integer epoch nanoseconds (see shared.timeutil)")
    T = np.asarray(T_odom_base, dtype=np.float64).reshape(-1, 4, 4)
    if stamps.shape != (T.shape[0],):
        raise ValueError(f"{stamps.shape[0]} stamps for {T.shape[0]} poses")
    t_xyz, q_xyzw = se3.to_translation_quaternion(T)
    values = np.hstack([t_xyz, q_xyzw])
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for stamp, row in zip(stamps.tolist(), values, strict=True):
        sec, nsec = divmod(int(stamp), NS_PER_S)
        lines.append(f"{sec}.{nsec:09d} " + " ".join(VALUE_FORMAT % v for v in row))
    return "\n".join(lines) + "\n"


def _stamp_ns(token: str) -> int:
    value = Decimal(token)
    if not value.is_finite():
        raise InvalidOperation
    return int((value * NS_PER_S).to_integral_value())


def parse_tum(
    text: str, source: str = "<tum>"
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """``(stamps_ns (N,) int64, T_odom_base (N, 4, 4))`` from TUM text; N may be 0.

    Raises :class:`TumFormatError` naming ``source`` and the 1-based line number for a wrong
    column count, a non-number, NaN/inf, a zero-norm quaternion or a timestamp that does not
    increase.
    """
    stamps: list[int] = []
    rows: list[list[float]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        where = f"{source}:{lineno}"
        tokens = line.split()
        if len(tokens) != TUM_COLUMNS:
            raise TumFormatError(
                f"{where}: expected {TUM_COLUMNS} columns 'timestamp tx ty tz qx qy qz qw', "
                f"got {len(tokens)}"
            )
        try:
            stamp = _stamp_ns(tokens[0])
            values = [float(tok) for tok in tokens[1:]]
        except (ValueError, InvalidOperation):
            raise TumFormatError(f"{where}: not a number in {line[:80]!r}") from None
        if not all(np.isfinite(values)):
            raise TumFormatError(f"{where}: NaN or infinite value in {line[:80]!r}")
        if float(np.linalg.norm(values[3:])) < se3.MIN_QUATERNION_NORM:
            raise TumFormatError(f"{where}: zero-norm quaternion")
        if stamps and stamp <= stamps[-1]:
            raise TumFormatError(
                f"{where}: timestamp {tokens[0]} does not increase (previous "
                f"{stamps[-1] / NS_PER_S:.9f})"
            )
        stamps.append(stamp)
        rows.append(values)
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 4, 4))
    mat = np.asarray(rows, dtype=np.float64)
    T = se3.from_translation_quaternion(mat[:, :3], mat[:, 3:])
    return np.asarray(stamps, dtype=np.int64), T
