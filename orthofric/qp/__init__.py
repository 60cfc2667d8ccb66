"""The QP layer: problem (2.1), convex sets, coarse space, transforms and solvers (KPRGP,
SMALSE-M, first-order). No dolfinx, nothing of contact."""
