"""Shared numerics, warnings and type aliases of ``sb3_pilco``."""
