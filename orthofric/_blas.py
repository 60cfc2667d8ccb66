"""OpenBLAS's thread count (``BLAS_THREADS``): one thread wherever the solver runs, and the
dense kernels' count where F or a factorisation asks for it. Below every layer, so that the QP
solver (which knows no FETI) and the FETI set-up share one setter: the thread count changes
the rounding of the BLAS kernels and with it the iteration counts."""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
from collections.abc import Callable, Iterator


class _BlasThreads:
    """OpenBLAS thread count. One thread by default, everywhere: level-1 BLAS on vectors of
    1e5 entries gains nothing from threads, and on shared cores threaded OpenBLAS loses badly
    (measured here with other jobs running: a 225k-entry axpy + dot 36x slower with 2 threads,
    the 1806 x 1806 x 256 GEMM of F 1.3x slower). ``ORTHOFRIC_BLAS_THREADS=n`` gives the dense
    kernels (factorisation, the F product) n threads, e.g. on an idle machine; the count is
    fixed, not chosen by timing, because it changes the rounding of the GEMM and with it the
    iteration counts. No-op without OpenBLAS.

    Nothing happens at import: the library is looked up and the variable read at first use;
    ``with BLAS_THREADS():`` runs the dense kernels with ``dense`` threads and leaves one."""

    def __init__(self) -> None:
        self._set: Callable[[int], None] | None = None
        self._looked_up = False

    def _setter(self) -> Callable[[int], None] | None:
        """openblas_set_num_threads of the OpenBLAS numpy/scipy/PETSc loaded (looked up once)."""
        if not self._looked_up:
            self._looked_up = True
            try:
                with open("/proc/self/maps") as fh:
                    paths = sorted({ln.split()[-1] for ln in fh
                                    if "openblas" in ln and ".so" in ln.split()[-1]})
                for p in paths:
                    self._set = ctypes.CDLL(p).openblas_set_num_threads
                    break
            except (OSError, AttributeError):
                self._set = None
        return self._set

    @functools.cached_property
    def dense(self) -> int:
        """Threads of the dense kernels: ``ORTHOFRIC_BLAS_THREADS`` (read once), default 1."""
        env = os.environ.get("ORTHOFRIC_BLAS_THREADS")
        return max(1, int(env)) if env else 1

    def set(self, n: int) -> None:
        """Set OpenBLAS's thread count to n."""
        setter = self._setter()
        if setter is not None:
            setter(int(n))

    @contextlib.contextmanager
    def __call__(self, n: int | None = None) -> Iterator[None]:
        """n threads (default ``dense``) inside the block, one after it."""
        self.set(self.dense if n is None else n)
        try:
            yield
        finally:
            self.set(1)


BLAS_THREADS = _BlasThreads()
