"""Tests of orthofric.feti."""
