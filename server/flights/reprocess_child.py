"""The reprocessing child: ``python -m server.flights.reprocess_child RAW OUT``.

Runs ``tam process``'s pipeline (default configuration) over the raw log ``RAW`` and writes the
trajectory to the TUM file ``OUT``. Talks to :mod:`server.flights.reprocess` on stdout, one line
each: ``progress <0-1>`` while registering scans, then ``result <json>`` (poses, sweeps,
knots_smoothed, warning) or ``error <message>`` (exit status 1). Other output (log records) is
passed through for the server's log.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

PROGRESS = "progress"
RESULT = "result"
ERROR = "error"


def _say(kind: str, text: str) -> None:
    sys.stdout.write(f"{kind} {text}\n")
    sys.stdout.flush()


def run(raw: Path, out: Path) -> dict[str, object]:
    """Process ``raw`` into ``out``; the summary for the ``result`` line."""
    from agent.odometry.config import TamConfig
    from agent.offline.log_data import load_raw_log, write_tum
    from agent.offline.process import process_log

    data = load_raw_log(raw)
    if not data.scans:
        raise ValueError(f"{raw.name} holds no laser scans")
    result = process_log(
        data, TamConfig(), on_progress=lambda done, total: _say(PROGRESS, f"{done / total:.4f}")
    )
    if not len(result.trajectory):
        raise ValueError(f"{raw.name}: the odometry produced no poses")
    write_tum(out, result.trajectory)
    return {
        "poses": len(result.trajectory),
        "sweeps": len(result.sweeps),
        "knots_smoothed": result.knots_smoothed,
        "warning": data.damage or None,
    }


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        _say(ERROR, "usage: python -m server.flights.reprocess_child RAW OUT")
        return 1
    try:
        summary = run(Path(args[0]), Path(args[1]))
    except Exception as exc:  # the server reports it as the job's error
        _say(ERROR, f"{type(exc).__name__}: {exc}".replace("\n", " "))
        return 1
    _say(RESULT, json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
