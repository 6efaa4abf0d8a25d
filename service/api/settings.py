"""Configuration of one API process (pydantic-settings, so the demo and `polewatch serve` build it the same
way, and every field can come from a ``POLEWATCH_<FIELD>`` variable, e.g. ``POLEWATCH_DB_URL``)."""
from __future__ import annotations

from pathlib import Path

from pydantic import Field

from schemas.settings import DEFAULT_DB_URL, CommonSettings


class Settings(CommonSettings):
    db_url: str = Field(DEFAULT_DB_URL, description="SQLAlchemy URL of the store")
    zenoh_mode: str = Field("peer", description="Zenoh session mode: peer, client or router")
    zenoh_connect: list[str] = Field(default_factory=list, description="Zenoh endpoints to connect to")
    zenoh_listen: list[str] = Field(default_factory=list, description="Zenoh endpoints to listen on")
    zenoh_config: str | None = Field(None, description="Zenoh config file of a secured bus (`polewatch certs`)")
    presence: bool = Field(True, description="hold a Zenoh session: agent presence and live alarm wake-ups")
    max_body_bytes: int = Field(1_048_576, gt=0, description="request bodies above this are refused with 413")
    body_timeout_s: float = Field(20.0, gt=0, description="a request body must arrive within this long (408) [s]")
    stream_poll_s: float = Field(1.0, gt=0, description="SSE/WebSocket read the event log at least this often [s]")
    stream_ping_s: float = Field(15.0, gt=0, description="SSE keep-alive comment interval [s]")
    db_retry_s: float = Field(2.0, ge=0, description="after a failed schema check, wait this long before trying again [s]")
    shelve_check_s: float = Field(5.0, gt=0, description="timed shelving is ended within this long of its end [s]")
    dashboard_dir: Path | None = Field(
        None, description="static files served at / (default: the built app of service/api/dashboard/)"
    )
    title: str = "PoleWatch API"
