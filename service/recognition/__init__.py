"""Fault recognition from pole features on measured records (seed stage iii)."""
