"""A loopback Zenoh pair for tests: a listening hub and an edge session connected to it."""
from __future__ import annotations

import pytest

from schemas.bus import free_tcp_port, open_session


@pytest.fixture
def bus():
    """(hub, edge): two real peer sessions on 127.0.0.1 (no scouting), closed after the test."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    hub = open_session("peer", listen=[endpoint])
    edge = open_session("peer", connect=[endpoint])
    yield hub, edge
    edge.close()
    hub.close()
