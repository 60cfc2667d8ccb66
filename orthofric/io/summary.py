"""summary.json: the record of a run written atomically as JSON (numpy values converted,
anything else refused by key)."""

from __future__ import annotations

from mpi4py import MPI

import dataclasses
import json
import logging
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)


def _to_json(obj: Any, where: str = "summary") -> Any:
    """Convert numpy scalars/arrays, dataclasses and paths to JSON types; NaN/inf -> None."""
    if isinstance(obj, Mapping):
        return {str(k): _to_json(v, f"{where}[{k!r}]") for k, v in obj.items()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return _to_json(dataclasses.asdict(obj), where)
    if isinstance(obj, np.ndarray):
        return _to_json(obj.tolist(), where)
    if isinstance(obj, np.generic):
        return _to_json(obj.item(), where)
    if isinstance(obj, (list, tuple)):
        return [_to_json(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (str, bool, int)):
        return obj
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"{where}: cannot write {type(obj).__name__} to JSON")


def write_summary(
    path: str | os.PathLike, summary: Mapping[str, Any], comm: MPI.Comm = MPI.COMM_WORLD
) -> None:
    """Write a study's machine-readable summary as JSON, on rank 0 of ``comm`` only.

    Not collective (no communication), so it may also be called inside ``if rank == 0``.
    The file appears atomically: it is written to a temporary file in the same folder and
    renamed, so a failed run never leaves a half-written summary. numpy scalars and arrays,
    dataclasses (e.g. solver result records) and paths are converted; non-finite floats
    become ``null``.

    Raises:
        TypeError: if a value cannot be represented in JSON (named by its key path).
    """
    if comm.rank != 0:
        return
    path = Path(path)
    text = json.dumps(_to_json(summary), indent=2, allow_nan=False) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    logger.info("wrote %s", path)
