"""The reprocessing child: ``python -m server.flights.reprocess_child RAW OUT [UNTIL_NS]``.

Runs ``tam process``'s pipeline (with the drone profile the log recorded, as ``tam process``
does) over the raw log ``RAW`` — from its
start (where the frame is anchored), up to ``UNTIL_NS`` if given (the flight's end: an agent's
log may go on long after it) — and writes the trajectory to the TUM file ``OUT``. Talks to
:mod:`server.flights.reprocess` on stdout, one line each: ``progress <0-1>`` while registering
scans, then ``result <json>`` (poses, sweeps, knots_smoothed, releveled_deg, warning) or
``error <message>`` (exit status 1). Other output (log records) is passed through for the
server's log.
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


def run(raw: Path, out: Path, until_ns: int | None = None) -> dict[str, object]:
    """Process ``raw`` (up to ``until_ns``) into ``out``; the summary for the ``result`` line."""
    import dataclasses

    from agent.offline.log_data import PoseSeries, load_raw_log, write_tum
    from agent.offline.process import process_log
    from agent.offline.setup import log_setup

    setup = log_setup(load_raw_log(raw))
    data = setup.data
    if until_ns is not None:
        ro = data.ro.stamps_ns <= until_ns
        data = dataclasses.replace(
            data,
            scans=[s for s in data.scans if s.stamp_ns <= until_ns],
            ro=PoseSeries(data.ro.stamps_ns[ro], data.ro.T[ro]),
        )
    if not data.scans:
        raise ValueError(f"{raw.name} holds no laser scans")
    result = process_log(
        data, setup.config, on_progress=lambda done, total: _say(PROGRESS, f"{done / total:.4f}")
    )
    if not len(result.trajectory):
        raise ValueError(f"{raw.name}: the odometry produced no poses")
    write_tum(out, result.trajectory)
    return {
        "poses": len(result.trajectory),
        "sweeps": len(result.sweeps),
        "knots_smoothed": result.knots_smoothed,
        "releveled_deg": result.releveled_deg,
        "warning": data.damage or None,
        "configuration": setup.description,
    }


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (2, 3) or (len(args) == 3 and not args[2].isdigit()):
        _say(ERROR, "usage: python -m server.flights.reprocess_child RAW OUT [UNTIL_NS]")
        return 1
    try:
        summary = run(Path(args[0]), Path(args[1]), int(args[2]) if len(args) == 3 else None)
    except Exception as exc:  # the server reports it as the job's error
        _say(ERROR, f"{type(exc).__name__}: {exc}".replace("\n", " "))
        return 1
    _say(RESULT, json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
