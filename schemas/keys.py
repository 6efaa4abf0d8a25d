"""Zenoh key expressions of the PoleWatch key space.

    pw/<site>/<machine>/<point>/win     window frames (edge -> worker), BLOCK congestion control
    pw/<site>/<machine>/<point>/poles   pole frames (worker or edge-side identifier -> anyone)
    pw/<site>/<machine>/<point>/ack     store confirmations (worker -> edge store-and-forward)
    pw/<site>/<machine>/<point>/gap     seqs the edge gave up on (buffer full), JSON GapFrame
    pw/<site>/<machine>/alarms          alarm events (service -> SCADA, dashboard)
    pw/<site>/<machine>/diagnosis       run diagnoses (diagnoser -> anyone), JSON DiagnosisMessage
    pw/<site>/<machine>/@alive          liveliness token of an edge agent
"""
from __future__ import annotations

import re

ROOT = "pw"
_NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")


def check_name(kind: str, value: str) -> str:
    """Site, machine and point names become key chunks: no '/', '*', '$', '#', '?', '@'."""
    if not isinstance(value, str) or not _NAME.fullmatch(value):  # fullmatch: '$' lets 'a\n' through
        raise ValueError(f"{kind} name {value!r} must be 1-64 characters of letters, digits, '_', '-', '.'")
    return value


def window_key(site: str, machine: str, point: str) -> str:
    return f"{ROOT}/{site}/{machine}/{point}/win"


def poles_key(site: str, machine: str, point: str) -> str:
    return f"{ROOT}/{site}/{machine}/{point}/poles"


def ack_key(site: str, machine: str, point: str) -> str:
    return f"{ROOT}/{site}/{machine}/{point}/ack"


def gap_key(site: str, machine: str, point: str) -> str:
    return f"{ROOT}/{site}/{machine}/{point}/gap"


def alarms_key(site: str, machine: str) -> str:
    return f"{ROOT}/{site}/{machine}/alarms"


def diagnosis_key(site: str, machine: str) -> str:
    return f"{ROOT}/{site}/{machine}/diagnosis"


def alive_key(site: str, machine: str) -> str:
    return f"{ROOT}/{site}/{machine}/@alive"


ALL_WINDOWS = f"{ROOT}/**/win"
ALL_POLES = f"{ROOT}/**/poles"
ALL_ALARMS = f"{ROOT}/**/alarms"
ALL_DIAGNOSES = f"{ROOT}/**/diagnosis"
ALL_ALIVE = f"{ROOT}/**/@alive"
ALL_GAPS = f"{ROOT}/**/gap"


def parse_alive_key(key: str) -> tuple[str, str]:
    """'pw/site/machine/@alive' -> (site, machine)."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != ROOT or parts[3] != "@alive":
        raise ValueError(f"not a liveliness key: {key!r}")
    return parts[1], parts[2]
