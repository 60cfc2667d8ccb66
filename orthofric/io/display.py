"""An off-screen X display for the 3D pictures.

Debian's VTK 9.3 renders only through X (``vtkXOpenGLRenderWindow``; no EGL or OSMesa build),
and aborts the whole process when it finds no X server. So every picture is drawn inside
:func:`offscreen_display`: it uses ``$DISPLAY`` when set; otherwise it starts a private
``Xvfb`` (Debian package ``xvfb``) on a display number the server picks itself
(``-displayfd``, no race with other users), points ``$DISPLAY`` at it for the duration of the
rendering and stops it afterwards. ``Xvfb`` is started under ``setpriv --pdeathsig`` when
available, so it dies with the process even if this is killed. Wrap several pictures in one
``with offscreen_display():`` to share one server. There is no fallback renderer: when pyvista
cannot render, a RuntimeError says why.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import shutil
import subprocess
from collections.abc import Iterator
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    pass


logger = logging.getLogger(__name__)


_XVFB_START_TIMEOUT = 20.0  # seconds


_display_depth = 0  # nesting depth of offscreen_display()


def _vtk_needs_x() -> bool:
    """Whether this VTK renders through X (True for Debian's build)."""
    import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL window class)
    from vtkmodules.vtkRenderingCore import vtkRenderWindow

    return vtkRenderWindow().GetClassName() == "vtkXOpenGLRenderWindow"


def _start_xvfb() -> tuple[subprocess.Popen, str]:
    """Start Xvfb on a free display number; return the process and ``":<n>"``."""
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        raise RuntimeError(
            "cannot render pictures: DISPLAY is not set and Xvfb is not installed "
            "(Debian package xvfb; VTK here renders only through an X server)"
        )
    read_fd, write_fd = os.pipe()
    cmd = [xvfb, "-displayfd", str(write_fd), "-screen", "0", "1920x1200x24", "-nolisten", "tcp"]
    setpriv = shutil.which("setpriv")
    if setpriv is not None:
        cmd = [setpriv, "--pdeathsig", "TERM", *cmd]
    try:
        proc = subprocess.Popen(
            cmd, pass_fds=(write_fd,), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )
    finally:
        os.close(write_fd)
    number = b""
    try:
        while not number.endswith(b"\n"):
            ready, _, _ = select.select([read_fd], [], [], _XVFB_START_TIMEOUT)
            chunk = os.read(read_fd, 32) if ready else b""
            if not chunk:
                break
            number += chunk
    finally:
        os.close(read_fd)
    if not number.strip().isdigit():
        _stop_xvfb(proc)
        err = proc.stderr.read().decode(errors="replace")[-2000:] if proc.stderr else ""
        raise RuntimeError(f"cannot render pictures: Xvfb did not start ({' '.join(cmd)}): {err}")
    display = ":" + number.decode().strip()
    logger.debug("started Xvfb pid %d on display %s", proc.pid, display)
    return proc, display


def _stop_xvfb(proc: subprocess.Popen) -> None:
    """Terminate an Xvfb started by :func:`_start_xvfb` and reap it."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stderr is not None:
        proc.stderr.close()


@contextlib.contextmanager
def offscreen_display() -> Iterator[None]:
    """Make VTK able to render off-screen for the duration of the block.

    Uses ``$DISPLAY`` when set; else, if VTK renders through X, starts a private Xvfb and sets
    ``$DISPLAY`` to it, restoring the environment and stopping the server on exit. Nested
    blocks share the outer one's display.

    Raises:
        RuntimeError: if no display is available and Xvfb cannot be started.
    """
    global _display_depth
    if _display_depth > 0 or os.environ.get("DISPLAY") or not _vtk_needs_x():
        _display_depth += 1
        try:
            yield
        finally:
            _display_depth -= 1
        return
    proc, display = _start_xvfb()
    os.environ["DISPLAY"] = display
    _display_depth += 1
    try:
        yield
    finally:
        _display_depth -= 1
        os.environ.pop("DISPLAY", None)
        _stop_xvfb(proc)
