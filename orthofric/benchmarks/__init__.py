"""Benchmarks built on the general path: producers of problems, with their studies."""
