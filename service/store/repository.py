"""The store's public functions in one namespace, for callers that import them from here (the
worker, the CLI, tests): re-exported, not defined, here. The modules they come from:

* :mod:`service.store.writes`: ``save_window(s)``, ``store_windows``, ``ensure_point``, ``check_frames``, writers
* :mod:`service.store.rollup`: ``HOUR_NS``, ``rebuild_hourly``
* :mod:`service.store.machines`: machines, points, mode tracks, reports
* :mod:`service.store.latest`: newest windows/poles/alarms per machine, window counts, stored seqs
* :mod:`service.store.queries`: ``PoleFilter``, pole pages (``pole_page``, ``bucket_page``,
  ``pole_history``, ``fleet_poles``)
* :mod:`service.store.aggregates`: ``fleet_aggregates``, ``pole_trend``, ``machines_zeta_below``

None of them commits; the caller does.
"""
from __future__ import annotations

from service.store.aggregates import fleet_aggregates, machines_zeta_below, pole_trend
from service.store.latest import count_windows, latest_modes, latest_windows, machine_alarms, stored_seqs, window_states
from service.store.machines import (
    find_machine,
    get_machine,
    list_machines,
    list_points,
    list_reports,
    list_runs,
    machine_names,
    mode_tracks,
    save_report,
    set_machine_type,
)
from service.store.paging import MAX_PAGE, decode_cursor, encode_cursor
from service.store.queries import PoleFilter, bucket_page, fleet_poles, newest_poles, pole_history, pole_page
from service.store.rollup import HOUR_NS, hourly_values, rebuild_hourly
from service.store.writes import (
    CORE_WRITER,
    CoreWriter,
    check_frames,
    ensure_point,
    insert_pole_rows,
    pole_rows,
    save_window,
    save_windows,
    store_windows,
    track_values,
)

__all__ = [
    "CORE_WRITER", "HOUR_NS", "MAX_PAGE", "CoreWriter", "PoleFilter", "bucket_page", "check_frames", "count_windows",
    "decode_cursor", "encode_cursor", "ensure_point", "find_machine", "fleet_aggregates", "fleet_poles", "get_machine",
    "hourly_values", "insert_pole_rows", "latest_modes", "latest_windows", "list_machines", "list_points",
    "list_reports", "list_runs", "machine_alarms", "machine_names", "machines_zeta_below", "mode_tracks", "pole_history",
    "newest_poles", "pole_page", "pole_rows", "pole_trend", "rebuild_hourly", "save_report", "save_window", "save_windows",
    "set_machine_type", "store_windows", "stored_seqs", "track_values", "window_states",
]
