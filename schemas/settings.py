"""The settings every PoleWatch process shares, in one place, read from ``POLEWATCH_*`` variables.

    POLEWATCH_DB_URL     SQLAlchemy URL of the store      (default sqlite:///var/polewatch.db)
    POLEWATCH_ROUTER     Zenoh endpoint(s) to connect to  (default tcp/127.0.0.1:7447; CLI: space-separated)
    POLEWATCH_API_HOST   interface the API binds          (default 127.0.0.1)
    POLEWATCH_API_PORT   TCP port of the API              (default 8000)
    POLEWATCH_LOG_LEVEL  debug | info | warning | error   (default info)

Command-line options override the environment (``polewatch/options.py`` gives every command the
same option for each of these, with the variable as its ``envvar``); the API's own settings
(``service.api.settings.Settings``) extend this class, so ``polewatch serve``, the demo and tests
build it the same way. A secret such as a database password belongs in the URL held by the
variable (or a file the deployment mounts), never in a command line.
"""
from __future__ import annotations

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from schemas.bus import DEFAULT_ROUTER

__all__ = ["DEFAULT_DB_URL", "ENV_PREFIX", "LOG_LEVELS", "CommonSettings", "env_name"]

ENV_PREFIX = "POLEWATCH_"
DEFAULT_DB_URL = "sqlite:///var/polewatch.db"
LOG_LEVELS = ("debug", "info", "warning", "error", "critical")


def env_name(field: str) -> str:
    """The environment variable of a settings field: ``db_url`` -> ``POLEWATCH_DB_URL``."""
    return ENV_PREFIX + field.upper()


class CommonSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, extra="ignore")

    db_url: str = Field(DEFAULT_DB_URL, description="SQLAlchemy URL of the store")
    router: str = Field(DEFAULT_ROUTER, description="Zenoh endpoint to connect to (the router)")
    api_host: str = Field("127.0.0.1", description="interface the API binds; 0.0.0.0 exposes it to the network")
    api_port: int = Field(8000, ge=1, le=65535, description="TCP port of the API")
    log_level: str = Field("info", description="log level of PoleWatch and Zenoh: " + ", ".join(LOG_LEVELS))

    @field_validator("log_level")
    @classmethod
    def _known_level(cls, v: str) -> str:
        if v.lower() not in LOG_LEVELS:
            raise ValueError(f"log level must be one of {', '.join(LOG_LEVELS)}, not {v!r}")
        return v.lower()

    @classmethod
    def default(cls, field: str) -> object:
        """The built-in default of ``field`` (what applies with no variable and no option)."""
        return cls.model_fields[field].get_default(call_default_factory=True)
