"""Validation scripts (run as modules, e.g. ``python -m validation.cross_validate``)."""
