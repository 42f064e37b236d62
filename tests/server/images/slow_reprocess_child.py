"""A stand-in reprocessing child for the shutdown test: reports some progress, then hangs."""

from __future__ import annotations

import sys
import time
from pathlib import Path

if __name__ == "__main__":
    Path(sys.argv[2]).write_text("# a part file being written\n")
    sys.stdout.write("progress 0.25\n")
    sys.stdout.flush()
    time.sleep(120)
