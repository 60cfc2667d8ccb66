"""In which precision F applies its dense blocks S: the options and the rule of "auto".

Mixed precision (``DualProblem.set_precision("mixed")``) keeps F in float64 and adds F_single,
F with float32 copies of S, for SMALSE-M's search directions; the gradient at the iterate and
every KKT test use the float64 F, so the tolerance means what it means in float64. It pays
where the products with S dominate an F application and take long enough: float32 halves
the bytes of S read (the DSYMV of a lone subdomain's S is memory bound) and SGEMM runs at
about twice DGEMM's flop rate, while the gradient replacements cost extra float64
applications and the float32 directions raise the count (two beams, level 1: 5-20 % more F,
no faster; level 4: 0.78x the solve time of double, BENCHMARKS.md). "auto" is therefore
mixed where the cost model's seconds of the S products per F application are at least
``MIXED_MIN_S_SECONDS`` and at least ``MIXED_MIN_S_SHARE`` of F's modelled time, double
elsewhere. The figures come from the cost model (``kplus.KplusCost``: the same rates at every
rank count), each group's weighted by its share of members on this rank and summed over the
ranks, so that every rank count makes the same choice.
"""

from __future__ import annotations

from mpi4py import MPI

from collections.abc import Iterable

import numpy as np

PRECISIONS = ("auto", "double", "mixed", "single")
"""How F applies the dense S (``DualProblem.set_precision``): "auto" (``auto_precision``);
float64 ("double"); float32 for SMALSE-M's search directions with the gradient and the
stopping test in float64 ("mixed"); float32 throughout ("single", the experiment whose KKT
test meets a float32 floor)."""

MIXED_MIN_S_SECONDS = 0.015
"""Modelled seconds of the S products per F application (all ranks) from which "auto" is
mixed. Two-beam lattice, Example 4 (cost model / measured per F, 21 Dec 2026, loaded):
level 2 8 ms (double: Table 1's counts), level 3 25 ms (mixed: 0.71-0.78x double's
solve time in CPU seconds), level 4 54 ms (mixed); the examples below 1 ms (double)."""

MIXED_MIN_S_SHARE = 0.5
"""Least share of the S products in F's modelled time for "auto" to be mixed: the sparse
solves of groups without S stay float64. The refined punch n = 12 (``kplus`` "auto": 21
"schur" and 13 "sparse" lone subdomains) has 12.5 ms of S against 50.7 ms of solves: double
(float32 S measured there: F 0.88x, for 150 MB of copies)."""


def s_seconds(groups: Iterable[tuple[object, int]], comm: MPI.Comm) -> tuple[float, float]:
    """(seconds of the S products, seconds of the sparse solves) of one F application by the
    cost model, over all ranks: ``groups`` yields (``KplusCost``, members on this rank) of
    each local group; a group's modelled time is weighted by the share of its members on this
    rank (its ``members`` are counted over all ranks). Collective."""
    dense = solves = 0.0
    for cost, local in groups:
        share = local / max(cost.members, 1)
        if cost.method == "dense":
            dense += share * cost.time_dense
        elif cost.method == "schur":
            dense += share * cost.time_schur
        else:
            solves += share * cost.time_sparse
    total = comm.allreduce(np.array([dense, solves]), op=MPI.SUM)
    return float(total[0]), float(total[1])


def auto_precision(s_time: float, solve_time: float) -> str:
    """The choice of "auto" from ``s_seconds``: "mixed" where the S products take at least
    ``MIXED_MIN_S_SECONDS`` per F application and ``MIXED_MIN_S_SHARE`` of it, else
    "double"."""
    big = s_time >= MIXED_MIN_S_SECONDS
    return "mixed" if big and s_time >= MIXED_MIN_S_SHARE * (s_time + solve_time) else "double"


def resolve(precision: str, s_time: float, solve_time: float) -> str:
    """The precision F uses for the option ``precision`` (``PRECISIONS``): "auto" resolved by
    ``auto_precision``, the others as given; ValueError naming the option otherwise."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {list(PRECISIONS)}, got {precision!r}")
    return auto_precision(s_time, solve_time) if precision == "auto" else precision


def single_bytes(groups: Iterable[tuple[object, int]], precision: str) -> int:
    """Bytes of the float32 copies of S that F_single keeps on this rank under the resolved
    ``precision`` ("mixed" or "single": 4 n² per group with S, where n is n_Γ for "dense" and
    the coupled dofs for "schur"; 0 for "double"). Under "mixed" the float64 S stays beside
    them (F, the gradient replacements): S then takes 1.5x its float64 bytes."""
    if precision == "double":
        return 0
    out = 0
    for cost, _ in groups:
        if cost.method == "dense":
            out += 4 * cost.n_gamma**2
        elif cost.method == "schur":
            out += 4 * cost.n_coupled**2
    return out
