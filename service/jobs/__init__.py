"""The diagnosis service (issue #16): close runs, queue one diagnosis job per closed run, claim it
with a lease, diagnose the run's archived samples against the machine's model (the code of
``polewatch diagnose --measured``), store the report, raise the `diagnosis` advisory, publish.

Modules: :mod:`~service.jobs.closing` (when a run is over), :mod:`~service.jobs.queue` (the
database queue), :mod:`~service.jobs.baseline` (the model version's baseline calibration),
:mod:`~service.jobs.diagnose` (one job), :mod:`~service.jobs.alarm` (the advisory),
:mod:`~service.jobs.publish` (Zenoh), :mod:`~service.jobs.runner` (the `polewatch diagnoser` loop).
"""
