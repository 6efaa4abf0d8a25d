"""How every PoleWatch process opens its Zenoh session: loopback by default, no multicast.

The Zenoh defaults listen on all interfaces and scout by multicast; a plant network must not see
either unless an operator asks for it, so this is the one place that builds a session config.
"""
from __future__ import annotations

import json
import socket
from collections.abc import Sequence

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A port the OS says is free now (for tests and the demo; racy by nature, so bind soon)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def zenoh_config(
    mode: str = "peer",
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
) -> zenoh.Config:
    """A session config: ``mode`` peer|client|router, explicit endpoints only, scouting off."""
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"zenoh mode must be peer, client or router, not {mode!r}")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


def open_session(mode: str = "peer", listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Session:
    """Open a session; the caller must ``close()`` it (an open session can hang the exit)."""
    return zenoh.open(zenoh_config(mode, listen, connect))
