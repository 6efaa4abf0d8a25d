"""The web dashboard: data routes under ``/api/v1/dashboard`` and the built static app at ``/``.

``create_app`` calls :func:`mount` (see ``service/api/app.py``). The front-end source is in
``frontend/`` (npm, esbuild); its built bundle is committed under ``static/`` so the API serves the
dashboard with no npm, CDN or internet at run time.
"""
from service.api.dashboard.routes import STATIC_DIR, mount, router

__all__ = ["STATIC_DIR", "mount", "router"]
