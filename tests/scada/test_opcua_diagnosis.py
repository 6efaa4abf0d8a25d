"""LastDiagnosis nodes of the OPC UA gateway (issue #16) read by a real asyncua client over a signed and
encrypted endpoint, on SQLite and PostgreSQL: the newest report's cause, gain, time and run; a newer
report replaces it at the next poll; a machine with no diagnosis shows the defaults; nobody can write."""
from __future__ import annotations

import asyncio
from datetime import UTC, datetime, timedelta

import pytest
from asyncua import ua

from service.api.auth import create_token
from tests.helpers.diagnoses import NOW, T0, diagnosed, seed_run
from tests.helpers.store import Session, db_url, engine  # noqa: F401 (both databases)
from tests.scada.opcclient import client, read_last_diagnosis, running_gateway

S = 1_000_000_000


@pytest.mark.timeout(90)
def test_client_reads_the_last_diagnosis_and_sees_a_newer_one(Session, tmp_path):  # noqa: F811
    with Session() as s:
        old = seed_run(s, "plant", "mill-3", "r0", t_start_ns=T0)
        diagnosed(s, old, "none", 0.01, created_at=NOW)
        run = seed_run(s, "plant", "mill-3", "r1", t_start_ns=T0 + 100 * S)
        diagnosed(s, run, "preload", 0.42, created_at=NOW + timedelta(minutes=3))
        seed_run(s, "plant", "fan-1", "f0", t_start_ns=T0, closed=False)
        s.commit()
        run_id = run.id
        token = create_token(s, "viewer", "scada")

    async def scenario(endpoint, tmp):
        async with await client(endpoint, tmp, "scada", token) as c:
            got = await read_last_diagnosis(c, "plant", "mill-3")
            assert got["Cause"] == "preload" and got["Gain"] == pytest.approx(0.42) and got["RunId"] == run_id
            assert got["Time"].replace(tzinfo=UTC) == NOW + timedelta(minutes=3)
            assert await read_last_diagnosis(c, "plant", "fan-1") == {
                "Cause": "", "Gain": 0.0, "Time": datetime(1970, 1, 1, tzinfo=UTC), "RunId": 0}
            idx = await c.get_namespace_index("urn:polewatch")
            cause = await c.nodes.objects.get_child([f"{idx}:PoleWatch", f"{idx}:plant.mill-3", f"{idx}:LastDiagnosis",
                                                     f"{idx}:Cause"])
            with pytest.raises(ua.UaStatusCodeError):
                await cause.write_value("none")
            # the next run of mill-3 is diagnosed healthy: the nodes follow within a poll or two
            with Session() as s:
                newer = seed_run(s, "plant", "mill-3", "r2", t_start_ns=T0 + 200 * S)
                diagnosed(s, newer, "none", 0.03, created_at=NOW + timedelta(minutes=9))
                s.commit()
                newer_id = newer.id
            for _ in range(200):
                got = await read_last_diagnosis(c, "plant", "mill-3")
                if got["RunId"] == newer_id:
                    break
                await asyncio.sleep(0.05)
            assert got["Cause"] == "none" and got["RunId"] == newer_id and got["Gain"] == pytest.approx(0.03)

    with running_gateway(Session, tmp_path) as (gw, endpoint, tmp):
        asyncio.run(scenario(endpoint, tmp))
        assert gw.update_errors == 0
