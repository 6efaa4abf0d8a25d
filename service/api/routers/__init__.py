"""One router per resource; :func:`service.api.app.create_app` includes them all under /api/v1."""
