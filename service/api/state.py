"""The compact per-machine state a SCADA system polls (assembled from the store's latest rows)."""
from __future__ import annotations

from datetime import datetime

from sqlalchemy.orm import Session

from schemas.alarms import ACTIVE_STATES, AlarmState, level_number
from schemas.api import MachineOut, MachineState, MachineStatus, ModeState, PointState, WorstAlarm
from service.api.presence import Presence
from service.store.latest import latest_modes, latest_windows, machine_alarms
from service.store.models import Alarm
from service.store.times import ns_to_datetime

# Among equal levels, the one needing attention first: unacknowledged before acknowledged.
_STATE_RANK = {AlarmState.unack.value: 3, AlarmState.rtn_unack.value: 2, AlarmState.latched.value: 2,
               AlarmState.ack.value: 1}
_ACTIVE = {s.value for s in ACTIVE_STATES}


def _worst(alarms: list[tuple[Alarm, str, str]]) -> tuple[Alarm, str, str] | None:
    active = [a for a in alarms if a[0].state in _ACTIVE]
    if not active:
        return None
    return max(active, key=lambda a: (level_number(a[0].level), _STATE_RANK.get(a[0].state, 0), -a[0].id))


def machine_states(session: Session, machines: list[MachineOut], presence: Presence | None) -> list[MachineState]:
    ids = [m.id for m in machines]
    windows = latest_windows(session, ids)
    latest = latest_modes(session, ids)
    alarms = machine_alarms(session, ids)
    out = []
    for m in machines:
        wins = windows.get(m.id, [])
        mine = alarms.get(m.id, [])
        points = [
            PointState(point=pname, seq=w.seq, t=ns_to_datetime(w.t1_ns), speed_rpm=w.speed_rpm, state=w.state,
                       quality=[str(q) for q in (w.quality or [])], ok=w.ok)
            for w, pname in wins
        ]
        modes = [
            ModeState(point=pname, channel=p.channel, mode=p.mode, f_hz=p.f_hz, zeta=p.zeta, f_sd=p.f_sd,
                      zeta_sd=p.zeta_sd, harmonic=p.harmonic, t=ns_to_datetime(p.t_ns))
            for p, pname in latest.get(m.id, [])
        ]
        worst = _worst(mine)
        quality = sorted({q for p in points for q in p.quality})
        if worst is not None and worst[0].level in ("danger", "alert"):
            status = MachineStatus(worst[0].level)
        elif not points:
            status = MachineStatus.no_data
        elif any(not p.ok for p in points):
            status = MachineStatus.not_ok
        else:
            status = MachineStatus.ok
        times: list[datetime] = [p.t for p in points] + [a.updated_at for a, _, _ in mine if a.updated_at]
        out.append(
            MachineState(
                machine_id=m.id, site=m.site, machine=m.name, type=m.type, status=status,
                worst_alarm=None if worst is None else WorstAlarm(
                    alarm_id=worst[0].id, rule_id=worst[0].rule_id, rule=worst[1], level=worst[0].level,
                    state=worst[0].state, point=worst[2], channel=worst[0].channel, value=worst[0].value,
                    class_name=worst[0].class_name, since=worst[0].active_since),
                active_alarms=sum(a.state in _ACTIVE for a, _, _ in mine),
                unacknowledged_alarms=sum(a.state in (AlarmState.unack.value, AlarmState.rtn_unack.value)
                                          for a, _, _ in mine),
                points=points, modes=modes, quality=quality,
                last_update=max(times) if times else None,
                present=None if presence is None or not presence.running else presence.is_present(m.site, m.name),
            )
        )
    return out
