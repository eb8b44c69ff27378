"""Helpers of ``benchmarks/heli_suite.py``: settings, runners, evaluation, scale-out, plots and the report."""
