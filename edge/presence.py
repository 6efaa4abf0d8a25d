"""Agent presence: a Zenoh liveliness token on ``pw/<site>/<machine>/@alive``.

The token lives as long as the session (or until :meth:`undeclare`); when the agent's process dies,
Zenoh withdraws it, so anyone with a liveliness subscriber (the API's ``/api/v1/agents``) sees
the agent disappear without a heartbeat protocol of our own.
"""
from __future__ import annotations

import zenoh

from schemas.keys import alive_key, check_name


def declare_presence(session: zenoh.Session, site: str, machine: str) -> zenoh.LivelinessToken:
    """Declare the agent alive; keep the returned token referenced, ``undeclare()`` it to leave."""
    return session.liveliness().declare_token(alive_key(check_name("site", site), check_name("machine", machine)))
