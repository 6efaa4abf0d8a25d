"""schemathesis against our own OpenAPI document: no 5xx, responses match their schemas, status codes
and content types are the documented ones. Runs in-process (ASGI) on a filled SQLite store."""
from __future__ import annotations

import os

import pytest

schemathesis = pytest.importorskip("schemathesis", reason="pip install schemathesis (4.x) to fuzz the API")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from schemathesis.checks import (  # noqa: E402
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)

from service.api.app import create_app  # noqa: E402
from service.api.settings import Settings  # noqa: E402
from tests.api.conftest import DAMPING_RULE, _tokens, feed  # noqa: E402

CHECKS = [not_a_server_error, response_schema_conformance, status_code_conformance, content_type_conformance]
# per operation (~30 operations); POLEWATCH_FUZZ_EXAMPLES=200 for a deeper run
EXAMPLES = int(os.environ.get("POLEWATCH_FUZZ_EXAMPLES", "12"))
_state: dict = {}


@pytest.fixture
def fuzz_app(db_url, sessions):
    from schemas.alarms import AlarmRuleIn
    from service.alarms import store as alarm_store

    _state["tokens"] = _tokens(sessions)
    feed(sessions, 0, 0.05)
    with sessions() as s:
        alarm_store.create_rule(s, AlarmRuleIn.model_validate(DAMPING_RULE))
        s.commit()
    for seq in range(1, 5):
        feed(sessions, seq, 0.02 if seq % 2 else 0.05)
    return create_app(Settings(db_url=db_url, presence=False))


def endless_streams(doc: dict) -> list[str]:
    """Paths of the operations whose 200 response is an event stream."""
    return sorted(path for path, ops in doc["paths"].items() for op in ops.values()
                  if "text/event-stream" in op.get("responses", {}).get("200", {}).get("content", {}))


def test_openapi_contract(fuzz_app):
    schema = schemathesis.openapi.from_asgi("/openapi.json", fuzz_app)
    # An endless event stream cannot be fuzzed by request/response (a valid request never returns):
    # every operation documented as text/event-stream is left out; test_stream.py and
    # test_diagnosis_stream.py cover them
    streams = endless_streams(fuzz_app.openapi())
    assert {"/api/v1/stream/alarms", "/api/v1/stream/diagnoses"} <= set(streams)
    schema = schema.exclude(path=streams)
    # The dashboard's own data routes are fuzzed by their owner, not here.
    schema = schema.exclude(tag="dashboard")
    # admin can reach every operation, so the fuzzing gets past auth into the handlers
    headers = {"Authorization": f"Bearer {_state['tokens']['admin']}"}
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 25
    failures = []
    for op in operations:

        @given(case=op.as_strategy())
        @settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)
        def check(case):
            case.call_and_validate(headers=headers, checks=CHECKS)

        try:
            check()
        except Exception as exc:  # noqa: BLE001 (collect every operation's failure, report them all)
            failures.append(f"{op.method.upper()} {op.path}: {exc}")
    assert not failures, "\n\n".join(failures)
