"""The one logging setup of every `polewatch` command.

Loggers are named ``polewatch.<part>[.<module>]`` (``polewatch.worker``, ``polewatch.edge.buffer``,
``polewatch.api.stream``), so ``polewatch`` is the one logger to filter on. This configures the
root handler once per process, with one format, at the level of ``--log-level`` /
``POLEWATCH_LOG_LEVEL``, and initialises Zenoh's own (Rust) log (from warn up unless debugging;
``RUST_LOG``, if set, wins).
"""
from __future__ import annotations

import logging

__all__ = ["FORMAT", "setup_logging"]

FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"
# Zenoh logs a lot at info (every link and route): it speaks from warn up unless debugging
_ZENOH_LEVELS = {"debug": "debug", "info": "warn", "warning": "warn", "error": "error", "critical": "error"}
_zenoh_done = False


def setup_logging(level: str = "info", *, zenoh: bool = True) -> None:
    """Log records at ``level`` and above to stderr; a later call changes the level (the last wins)."""
    global _zenoh_done
    lvl = level.lower()
    # no-op where the root logger has a handler already (pytest's, an embedding application's)
    logging.basicConfig(level=lvl.upper(), format=FORMAT)
    logging.getLogger().setLevel(lvl.upper())
    if zenoh and not _zenoh_done:
        import zenoh as z

        # Zenoh's subscriber is process-wide and set once; RUST_LOG, if set, takes precedence.
        z.init_log_from_env_or(_ZENOH_LEVELS.get(lvl, "warn"))
        _zenoh_done = True
