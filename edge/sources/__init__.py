"""Acquisition sources: simulator and file replay."""
