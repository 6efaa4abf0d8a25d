"""Identification core: recursive AR/ARX pole estimation with confidence ellipses."""
