"""Edge agents seen through their Zenoh liveliness tokens."""
from __future__ import annotations

from fastapi import APIRouter

from schemas.api import AgentList, AgentOut
from service.api.auth import Viewer
from service.api.deps import API_PREFIX, PresenceDep, SessionDep
from service.store.machines import list_machines

router = APIRouter(prefix=API_PREFIX, tags=["agents"])


@router.get("/agents", response_model=AgentList,
            summary="Edge agents present now (and those that left since the API started)",
            description="Follows the liveliness tokens `pw/<site>/<machine>/@alive`: an agent appears when its "
            "token is declared and disappears when its session closes or dies.")
def list_agents(session: SessionDep, presence: PresenceDep, _: Viewer) -> AgentList:
    if presence is None:
        return AgentList(zenoh="off", items=[])
    ids = {(m.site, m.name): m.id for m in list_machines(session)}
    return AgentList(
        zenoh="ok" if presence.running else "error",
        items=[AgentOut(site=a.site, machine=a.machine, present=a.present, since=a.since,
                        machine_id=ids.get((a.site, a.machine))) for a in presence.agents()],
    )
