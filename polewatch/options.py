"""Command-line options shared by the `polewatch` commands: one definition per setting.

Each takes its default from :class:`schemas.settings.CommonSettings` and its environment variable
from the same place (``envvar=``, shown in ``--help``), so ``POLEWATCH_DB_URL`` means the same to
every command and a deployment sets it once:

    def worker(db: str = options.db(), connect: list[str] = options.connect(), ...)

Precedence: the option on the command line, then the variable, then the built-in default.
"""
from __future__ import annotations

from typing import Any

import typer

from schemas.settings import LOG_LEVELS, CommonSettings, env_name

__all__ = ["api_host", "api_port", "connect", "db", "log_level", "router"]

DB_HELP = "SQLAlchemy URL of the store: sqlite:///var/polewatch.db or postgresql+psycopg://user@host/db"


def _default(field: str) -> Any:
    return CommonSettings.default(field)


def db(text: str = DB_HELP) -> Any:
    """``--db URL`` (``POLEWATCH_DB_URL``)."""
    return typer.Option(_default("db_url"), "--db", envvar=env_name("db_url"), show_envvar=True, help=text)


def connect(text: str = "Zenoh endpoints to connect to") -> Any:
    """``--connect ENDPOINT`` (repeatable; ``POLEWATCH_ROUTER``, space-separated for several)."""
    return typer.Option([_default("router")], "--connect", envvar=env_name("router"), show_envvar=True, help=text)


def router(text: str = "Zenoh router endpoint") -> Any:
    """``--router ENDPOINT`` (one endpoint; ``POLEWATCH_ROUTER``)."""
    return typer.Option(_default("router"), "--router", envvar=env_name("router"), show_envvar=True, help=text)


def api_host(text: str = "interface to bind; 0.0.0.0 exposes the API to the network") -> Any:
    return typer.Option(_default("api_host"), "--host", envvar=env_name("api_host"), show_envvar=True, help=text)


def api_port(text: str = "TCP port of the API") -> Any:
    return typer.Option(_default("api_port"), "--port", min=1, max=65535, envvar=env_name("api_port"),
                        show_envvar=True, help=text)


def log_level(default: str | None = None) -> Any:
    """``--log-level LEVEL`` (``POLEWATCH_LOG_LEVEL``): PoleWatch's loggers and Zenoh's."""
    return typer.Option(default or _default("log_level"), "--log-level", envvar=env_name("log_level"),
                        show_envvar=True, callback=_check_level, help="log level: " + " | ".join(LOG_LEVELS))


def _check_level(value: str) -> str:
    if value.lower() not in LOG_LEVELS:
        raise typer.BadParameter(f"must be one of {', '.join(LOG_LEVELS)}, not {value!r}")
    return value.lower()


