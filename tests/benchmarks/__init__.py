"""Tests of the two-beam benchmark (orthofric.benchmarks.two_beams)."""
