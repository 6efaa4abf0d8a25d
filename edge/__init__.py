"""Edge agents: sources, keyphasor, transient capture, windowing, publishing, store-and-forward.

Imports `schemas`, and `service.physics` for the simulator source only.
"""
