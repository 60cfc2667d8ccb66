"""Tests of orthofric.qp."""
