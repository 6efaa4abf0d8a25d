"""The worker: subscribe -> identify -> store -> evaluate alarms -> publish (issue #9, split in #17).

Modules, one job each:

* :mod:`.runner` -- :class:`Worker`: the Zenoh subscription, the queue, the processing thread(s)
  (``stages=2``: identification overlapping the store) and :func:`window_key_of`;
* :mod:`.drain` -- :class:`DrainPolicy`: how many frames the next batch takes (slow start,
  doubling while a backlog lasts, time budget);
* :mod:`.pipeline` -- :class:`Pipeline`: one batch without threads, decode -> identify -> store ->
  publish, with typed slots (:class:`Prepared`);
* :mod:`.points` -- :class:`PointMemory`: per point, the identification carry
  (:class:`service.ident.PointCarry`) and the seqs stored recently;
* :mod:`.sinks` -- :class:`Sink`, :class:`BatchedSink` (default), :class:`ReferenceSink`,
  :func:`worker_path` (``polewatch worker --path fast|legacy``);
* :mod:`.publish` -- :class:`Publishers`: ack, pole frames, alarm events;
* :mod:`.stats` -- :class:`WorkerStats`; :mod:`.metrics` -- the stats as Prometheus metrics.

Throughput (issue #9): the processing thread drains up to ``batch_size`` frames and, with the
default :class:`BatchedSink` and :func:`service.ident.identify_frames`, handles them together:
identification stacked across points (in waves of at most one window per point so each point's
state advances exactly as frame after frame), one bulk ingest with cached site/machine/point ids,
one batched alarm evaluation with cached rules, one commit. ``worker_path("legacy", ...)`` is the
per-window reference; tests/worker hold the two equal row by row. docs/worker-throughput.md.
"""
from service.worker.drain import DrainPolicy
from service.worker.pipeline import Pipeline, Prepared
from service.worker.points import RECENT_SEQS, PointMemory
from service.worker.publish import Publishers
from service.worker.runner import Worker, window_key_of
from service.worker.sinks import PATHS, BatchedSink, Identified, ReferenceSink, Sink, Stored, worker_path
from service.worker.stats import WorkerStats

__all__ = ["Worker", "WorkerStats", "DrainPolicy", "window_key_of", "Sink", "BatchedSink", "ReferenceSink",
           "worker_path", "PATHS", "Pipeline", "Prepared", "Identified", "Stored", "PointMemory", "Publishers",
           "RECENT_SEQS"]
