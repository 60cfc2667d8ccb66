"""Tests of orthofric.model."""
