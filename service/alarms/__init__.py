"""Alarm engine: region, distance, rate and floor rules; ISA-18.2 lifecycle; reference classes."""
