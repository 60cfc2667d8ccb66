"""Helpers of the tests of orthofric.feti."""

import numpy as np


def apply_f(dual, x: np.ndarray) -> np.ndarray:
    """F x on this rank's rows (x: this rank's block of λ), as a numpy array."""
    xv, yv = dual.create_vec(), dual.create_vec()
    xv.getArray()[:] = x
    dual.F.mult(xv, yv)
    out = yv.getArray(readonly=True).copy()
    xv.destroy()
    yv.destroy()
    return out
