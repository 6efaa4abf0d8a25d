"""Composition root: the `polewatch` command line and the one-process demo.

The only package that imports both `edge` and `service`.
"""
