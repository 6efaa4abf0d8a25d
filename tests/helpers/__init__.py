"""Helpers shared by several test areas (imported as ``tests.helpers.<module>``; no fixtures are
defined in conftests for use by other areas)."""
