"""The `diagnosis` advisory of a finished run: the verdict handed to the alarm engine's
``diagnosis`` rule kind (:mod:`service.alarms.diagnosis`), in the report's transaction."""
from __future__ import annotations

from datetime import datetime

from sqlalchemy.orm import Session

from schemas.alarms import AlarmEventOut
from service.alarms.diagnosis import RunVerdict, ensure_default_rule, evaluate_run

__all__ = ["raise_or_clear", "ensure_default_rule"]


def raise_or_clear(session: Session, *, machine_id: int, point_id: int, run_id: int, cause: str, gain: float,
                   names: tuple[str, str, str], run_label: str, now: datetime) -> list[AlarmEventOut]:
    """Step the machine's diagnosis rules on one verdict: a named cause activates the advisory
    (naming it), ``none`` clears it, ``unexplained`` holds it. Does not commit."""
    return evaluate_run(session, RunVerdict(machine_id=machine_id, point_id=point_id, run_id=run_id, cause=cause,
                                            gain=gain, names=names, run_label=run_label), now=now)
