"""Benchmark scripts; ``benchmarks.suite`` holds the helpers of ``heli_suite.py``."""
