"""Tests of orthofric.io."""
