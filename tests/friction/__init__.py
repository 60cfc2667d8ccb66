"""Tests of orthofric.friction."""
