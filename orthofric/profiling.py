"""PETSc log events of orthofric's parts, so that ``-log_view`` gives the profile.

Each part of the solve that the benchmarks time is one PETSc event, named "orthofric: ...":
F applications, coarse-problem solves, projections onto Λ, and the set-up stages (K⁺ and S,
the dual). ``-log_view`` (or ``PETSc.Log.begin()`` and ``event(key).getPerfInfo()``) reports
their counts and times beside PETSc's own. Events are created on first use, after PETSc is
initialised.
"""

from __future__ import annotations

from petsc4py import PETSc

import functools

EVENTS: dict[str, str] = {
    "F": "orthofric: F = B S B^T",
    "coarse": "orthofric: coarse solve (GG^T)^-1",
    "coarse_projector": "orthofric: coarse projector G^T(GG^T)^-1 G",
    "setup_coarse": "orthofric: set-up coarse space (GG^T, factor)",
    "projection": "orthofric: projection onto Lambda",
    "setup_kplus": "orthofric: set-up K+ and S",
    "setup_dual": "orthofric: set-up dual (B, G, d)",
}
"""Key -> PETSc event name."""

_created: dict[str, PETSc.Log.Event] = {}


def event(key: str) -> PETSc.Log.Event:
    """The PETSc log event of ``key`` (one of :data:`EVENTS`); a context manager."""
    if key not in _created:
        _created[key] = PETSc.Log.Event(EVENTS[key])
    return _created[key]


def timed(key: str):
    """Decorator: run the function inside the PETSc event of ``key``."""

    def wrap(fn):
        @functools.wraps(fn)
        def inner(*args, **kwargs):
            with event(key):
                return fn(*args, **kwargs)

        return inner

    return wrap
