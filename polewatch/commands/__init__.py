"""One module per `polewatch` sub-command (or group); each defines ``register(app)``."""
