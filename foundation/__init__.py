"""Foundations every other package imports downward: the parameter loader and data, signal-name tables, value coercion.

Nothing here imports ``plant``, ``controller``, ``observer``, ``fmus``, ``master`` or ``coopfmu``.
"""
