"""Zenoh session configurations for TAM (DESIGN §5), as JSON5 text: pure, no sessions opened.

The server listens as a router (default ``tcp/127.0.0.1:7447``); agents connect to it and retry
forever; multicast scouting is off; the lease is short so a lost link shows within 2 s.
"""

from __future__ import annotations

import json

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LEASE_MS = 1000
"""Transport lease: a silent peer is dropped after this (a lost link shows within ~2 s)."""
KEEP_ALIVE_PER_LEASE = 4


def _common(mode: str) -> dict[str, object]:
    return {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": LEASE_MS, "keep_alive": KEEP_ALIVE_PER_LEASE}}},
    }


def router_config(listen: list[str] | None = None, connect: list[str] | None = None) -> str:
    """A router that listens on ``listen`` (default loopback :7447) — the server's session."""
    cfg = _common("router")
    cfg["listen"] = {"endpoints": listen or [DEFAULT_ENDPOINT]}
    if connect:
        cfg["connect"] = {"endpoints": connect}
    return json.dumps(cfg)


def client_config(connect: list[str] | None = None) -> str:
    """A client that connects to ``connect`` (default loopback :7447) and retries forever —
    an agent's or a tool's session."""
    cfg = _common("client")
    cfg["connect"] = {
        "endpoints": connect or [DEFAULT_ENDPOINT],
        "timeout_ms": -1,
        "exit_on_failure": False,
    }
    return json.dumps(cfg)
