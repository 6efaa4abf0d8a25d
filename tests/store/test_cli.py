"""`polewatch db` commands on a SQLite store."""
from __future__ import annotations

import json

from typer.testing import CliRunner

from polewatch.cli import app
from schemas.classes import ReferenceClass
from service.alarms.store import list_classes
from service.store import repository as repo
from service.store.db import make_engine, session_factory

from .conftest import window

runner = CliRunner()


def test_upgrade_then_import_and_export_classes(tmp_path):
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    r = runner.invoke(app, ["db", "upgrade", "--db", url])
    assert r.exit_code == 0, r.output
    eng = make_engine(url)
    with session_factory(eng)() as s:
        repo.save_window(s, *window(0))
        s.commit()
    cls = ReferenceClass(name="rub", features=["f_hz", "zeta"], mean=[47.0, 0.03], cov=[[0.1, 0], [0, 1e-4]], n=40,
                         source="sim:rub")
    src = tmp_path / "classes.json"
    src.write_text(json.dumps([cls.model_dump()]))
    r = runner.invoke(app, ["db", "classes-import", str(src), "--machine", "s1/m1", "--db", url])
    assert r.exit_code == 0, r.output
    with session_factory(eng)() as s:
        assert list_classes(s, machine_id=repo.find_machine(s, "s1", "m1")) == [cls]
        assert list_classes(s) == []  # not fleet-wide
    out = tmp_path / "out.json"
    r = runner.invoke(app, ["db", "classes-export", str(out), "--machine", "s1/m1", "--db", url])
    assert r.exit_code == 0, r.output
    assert [ReferenceClass.model_validate(d) for d in json.loads(out.read_text())] == [cls]
    r = runner.invoke(app, ["db", "classes-import", str(src), "--machine", "s1/nope", "--db", url])
    assert r.exit_code != 0 and "no machine" in r.output
    eng.dispose()
