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
TUM_FIELDS = "timestamp tx ty tz qx qy qz qw"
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
    sec, nsec = np.divmod(stamps.astype(np.int64), NS_PER_S)
    row_format = "%d.%09d" + f" {VALUE_FORMAT}" * (TUM_COLUMNS - 1)
    lines = [f"# {TUM_FIELDS}"]
    lines.extend(
        row_format % (s, ns, *v)
        for s, ns, v in zip(
            sec.tolist(), nsec.tolist(), np.hstack([t_xyz, q_xyzw]).tolist(), strict=True
        )
    )
    return "\n".join(lines) + "\n"


def _stamp_ns(token: str) -> int:
    """Exact epoch ns of a decimal seconds token (any float notation; NaN/inf rejected)."""
    whole, _, frac = token.partition(".")
    if whole.isdigit() and (frac.isdigit() or not frac) and len(frac) <= 9:  # fast path
        return int(whole) * NS_PER_S + int(frac.ljust(9, "0"))
    value = Decimal(token)
    if not value.is_finite():
        raise InvalidOperation
    return int((value * NS_PER_S).to_integral_value())


def _first_bad_row(stamps: npt.NDArray[np.int64], mat: npt.NDArray[np.float64]) -> tuple[int, str]:
    """``(row, reason)`` of the first row breaking a value rule, or ``(len, "")`` if none."""
    finite = np.asarray(np.isfinite(mat).all(axis=1))
    norm = np.linalg.norm(np.where(finite[:, None], mat[:, 3:], 1.0), axis=1)
    increasing = np.concatenate([[True], np.diff(stamps) > 0])
    checks = (
        (~finite, "NaN or infinite value"),
        (norm < se3.MIN_QUATERNION_NORM, "zero-norm quaternion"),
        (~increasing, "timestamp does not increase"),
    )
    found = [(int(np.argmax(bad)), reason) for bad, reason in checks if bad.any()]
    return min(found, default=(stamps.size, ""))


def parse_tum(
    text: str, source: str = "<tum>"
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """``(stamps_ns (N,) int64, T_odom_base (N, 4, 4))`` from TUM text; N may be 0.

    Raises :class:`TumFormatError` naming ``source`` and the 1-based line number of the first
    bad line: a wrong column count, a non-number, NaN/inf, a zero-norm quaternion or a timestamp
    that does not increase.
    """
    linenos: list[int] = []
    stamps_list: list[int] = []
    rows: list[list[float]] = []
    error: tuple[int, str] | None = None  # (line number, message) of a per-line error
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        tokens = line.split()
        if len(tokens) != TUM_COLUMNS:
            message = f"expected {TUM_COLUMNS} columns '{TUM_FIELDS}', got {len(tokens)}"
            error = (lineno, message)
            break
        try:
            stamps_list.append(_stamp_ns(tokens[0]))
            row = [float(tok) for tok in tokens[1:]]
        except (ValueError, InvalidOperation):
            stamps_list = stamps_list[: len(rows)]
            error = (lineno, f"not a number in {line[:80]!r}")
            break
        linenos.append(lineno)
        rows.append(row)
    stamps = np.asarray(stamps_list, dtype=np.int64)
    mat = np.asarray(rows, dtype=np.float64).reshape(-1, TUM_COLUMNS - 1)
    bad_row, reason = _first_bad_row(stamps, mat)
    if bad_row < stamps.size:
        error = (linenos[bad_row], reason)
    if error is not None:
        raise TumFormatError(f"{source}:{error[0]}: {error[1]}")
    if stamps.size == 0:
        return stamps, np.zeros((0, 4, 4))
    return stamps, se3.from_translation_quaternion(mat[:, :3], mat[:, 3:])
