"""The database unreachable: 503 with a clear message (never 500), and recovery without a restart."""
from __future__ import annotations

import shutil

from fastapi.testclient import TestClient

from service.api.app import create_app
from service.api.settings import Settings


def test_sqlite_unreachable_then_back(tmp_path):
    data = tmp_path / "data"
    url = f"sqlite:///{data / 'pw.db'}"
    app = create_app(Settings(db_url=url, presence=False, db_retry_s=0))
    # make the database file impossible to open: its directory becomes a plain file
    shutil.rmtree(data)
    data.write_text("not a directory")
    with TestClient(app) as c:
        h = {"Authorization": "Bearer pw_whatever"}
        r = c.get("/api/v1/machines", headers=h)
        assert r.status_code == 503
        assert r.json()["detail"].startswith("database unavailable") and r.headers["retry-after"]
        health = c.get("/healthz")
        assert health.status_code == 200 and health.json()["database"] == "unavailable"
        assert health.json()["status"] == "degraded"
        # the database comes back: the schema is created lazily and a token can be made
        data.unlink()
        data.mkdir()
        assert c.get("/healthz").json()["database"] == "ok"
        from service.api.auth import create_token

        with app.state.db.session() as s:
            tok = create_token(s, "viewer", "late")
        r = c.get("/api/v1/machines", headers={"Authorization": f"Bearer {tok}"})
        assert r.status_code == 200 and r.json() == {"items": []}
