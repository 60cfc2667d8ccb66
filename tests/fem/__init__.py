"""Tests of orthofric.fem."""
