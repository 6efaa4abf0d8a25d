"""Order tracking (issue #16): Bode/polar series of a run, the 1X-filtered orbit of a window, and
the slow-roll runout vectors of a machine (read: viewer; set: engineer)."""
from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query

from schemas.orders import BodeSeries, Orbit, RunoutIn, RunoutList
from service.api.auth import Engineer, Viewer
from service.api.deps import API_PREFIX, IdPath, SessionDep, not_found
from service.store import orders as store
from service.store.machines import get_machine

router = APIRouter(prefix=API_PREFIX, tags=["orders"])

TAG = {"name": "orders", "description":
       "Order tracking: 1X and 2X vectors of every window with a keyphasor, as Bode/polar series per run, "
       "1X-filtered orbits per window, and the slow-roll runout subtracted on request. An order-k vector is "
       "the complex amplitude `re_m + j im_m` [m] of the k-X component of one probe referred to the "
       "keyphasor: the component is `amp_m cos(k theta - phase)` with theta the shaft angle since the "
       "pulse, `amp_m` zero to peak in metres (x 1e6 for um), `phase_deg` the phase lag of the positive "
       "peak after the pulse in [0, 360) (it grows by ~90 deg through a critical speed)."}

Order = Annotated[int, Query(ge=1, le=2, description="1 for 1X, 2 for 2X")]
Compensate = Annotated[bool, Query(description="subtract the point's slow-roll runout vector "
                                               "(GET /machines/{id}/runout); nothing is subtracted where none is known")]


def _missing(exc: LookupError) -> HTTPException:
    return HTTPException(404, str(exc))


@router.get("/runs/{run_id}/bode", response_model=BodeSeries,
            responses={404: {"description": "no such run, point, or no vectors of that channel and order"}},
            summary="Bode / polar series of one order of one probe over a run",
            description="One point per stored window of the run, sorted by time: speed [rpm], amplitude [m] and "
            "phase lag [deg] for a Bode plot, `re_m`/`im_m` for a polar plot, with standard deviations. Windows "
            "that failed a quality check are left out unless `ok_only=false` (each point says `ok`).")
def get_bode(
    run_id: IdPath, session: SessionDep, _: Viewer,
    point: Annotated[str | None, Query(min_length=1, max_length=64,
                                       description="measurement point name (default: the run's first by name)")] = None,
    channel: Annotated[Literal["x", "y"], Query(description="probe channel")] = "x",
    order: Order = 1,
    compensate: Compensate = False,
    ok_only: Annotated[bool, Query(description="leave out quality-flagged windows")] = True,
) -> BodeSeries:
    try:
        return store.bode_series(session, run_id, point=point, channel=channel, order=order, compensate=compensate,
                                 ok_only=ok_only)
    except LookupError as exc:
        raise _missing(exc) from None


@router.get("/windows/{window_id}/orbit", response_model=Orbit,
            responses={404: {"description": "no such window, or it has no x and y vectors of that order"}},
            summary="Order-filtered orbit of one window (an ellipse over one shaft turn)",
            description="x and y of the order-k component at 64 shaft angles over one turn, starting at the "
            "keyphasor mark (`key_index` 0), built from the window's stored vectors: the orbit without noise, "
            "other orders or the shaft's mean position.")
def get_orbit(window_id: IdPath, session: SessionDep, _: Viewer, order: Order = 1,
              compensate: Compensate = False) -> Orbit:
    try:
        return store.orbit(session, window_id, order=order, compensate=compensate)
    except LookupError as exc:
        raise _missing(exc) from None


@router.get("/machines/{machine_id}/runout", response_model=RunoutList,
            responses={404: {"description": "no such machine"}},
            summary="Slow-roll runout vectors of a machine",
            description="Per point, channel and order: learned by the worker as the running mean of quality-OK "
            "windows in the slow-roll band `slow_roll_rpm` (`source: learned`, `n` windows), or set by an "
            "engineer (`source: set`).")
def get_runout(machine_id: IdPath, session: SessionDep, _: Viewer) -> RunoutList:
    if get_machine(session, machine_id) is None:
        raise not_found(f"machine {machine_id}")
    return store.get_runouts(session, machine_id)


@router.put("/machines/{machine_id}/runout", response_model=RunoutList,
            responses={404: {"description": "no such machine"},
                       422: {"description": "invalid vector, or a point the machine does not have"}},
            summary="Set runout vectors of a machine (engineer)",
            description="Each item sets one vector by amplitude [m] and phase lag [deg] (as read off a slow-roll "
            "Bode), or with `learn: true` drops it so the worker learns it again. Items not named are kept. "
            "Returns all the machine's vectors.")
def put_runout(machine_id: IdPath, body: RunoutIn, session: SessionDep, who: Engineer) -> RunoutList:
    if get_machine(session, machine_id) is None:
        raise not_found(f"machine {machine_id}")
    try:
        out = store.set_runouts(session, machine_id, body.items, user=who.name)
    except LookupError as exc:
        session.rollback()
        raise HTTPException(422, str(exc)) from None
    session.commit()
    return out
