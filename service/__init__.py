"""The service side: identification worker, rotor model, diagnosis, store, alarms, API.

Nothing in `service` imports `edge`.
"""
