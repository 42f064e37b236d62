"""An independent SCIP client (PyPI ``hokuyolx``, TCP only) reads our emulator via socat.

CI installs socat with ``apt-get install -y socat`` and hokuyolx with ``pip install hokuyolx``.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agent.emulators.hokuyo import HokuyoEmulator

hokuyolx = pytest.importorskip("hokuyolx", reason="pip install hokuyolx")

CONNECT_TIMEOUT_S = 5.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening(port: int) -> bool:
    """Whether something listens on 127.0.0.1:port (without connecting: socat accepts once)."""
    listen_state = "0A"
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[1] == f"0100007F:{port:04X}" and fields[3] == listen_state:
            return True
    return False


@pytest.fixture
def laser(tmp_path: Path) -> Iterator[tuple[HokuyoEmulator, object]]:
    socat = shutil.which("socat")
    if socat is None:
        pytest.skip("socat is not installed (apt-get install -y socat)")
    link = str(tmp_path / "ttyURG")
    port = _free_port()
    with HokuyoEmulator(link, loop_s=1.0) as emulator:
        bridge = subprocess.Popen(
            [socat, f"TCP-LISTEN:{port},bind=127.0.0.1,reuseaddr", f"FILE:{link},raw,echo=0"]
        )
        try:
            deadline = time.monotonic() + CONNECT_TIMEOUT_S
            while not _listening(port):
                assert time.monotonic() < deadline, "socat did not listen"
                time.sleep(0.02)
            lx = hokuyolx.HokuyoLX(
                addr=("127.0.0.1", port), tsync=False, convert_time=False, buf=65536
            )
            yield emulator, lx
            lx.close()
        finally:
            bridge.terminate()
            bridge.wait(timeout=5.0)


def test_hokuyolx_reads_parameters_and_scans(laser: tuple[HokuyoEmulator, object]) -> None:
    emulator, lx = laser
    params = lx.sensor_parameters()  # type: ignore[attr-defined]
    assert params["MODL"] == "UTM-30LX"
    assert (params["DMIN"], params["DMAX"], params["ARES"]) == (23, 60000, 1440)
    assert (params["AMIN"], params["AMAX"], params["AFRT"], params["SCAN"]) == (0, 1080, 540, 2400)
    assert lx.version()["PROT"] == "SCIP 2.0"  # type: ignore[attr-defined]
    for _ in range(5):
        _, single = lx.get_dist()  # type: ignore[attr-defined]
        assert single.shape == (1081,)
    # hokuyolx frames replies by reading until "\n\n", so two scans arriving in one TCP read
    # break it (its limitation, not the wire's): ask for every 5th scan, 125 ms apart.
    by_stamp = {}
    for scan, stamp, _ in lx.iter_dist(scans=8, skips=4):  # type: ignore[attr-defined]
        by_stamp[stamp] = scan
    assert len(by_stamp) == 8
    gaps_ms = np.diff(sorted(by_stamp))
    assert np.all((gaps_ms >= 124) & (gaps_ms <= 126))
    sent = {s.sensor_ms: s.values for s in emulator.sent}
    for stamp, scan in by_stamp.items():
        np.testing.assert_array_equal(scan, sent[stamp])
