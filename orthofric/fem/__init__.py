"""Finite elements: mesh utilities, dolfinx assembly of elasticity, the contact interface."""
