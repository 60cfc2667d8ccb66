"""Input and output: field files (XDMF, VTK) and their readers, the summary, the paper's
tables, FCLIB, an off-screen display and the pictures.

The names a user reads results with are here: ``read_grid`` (a .pvd as one pyvista grid),
``render`` (a 3D picture of a field) and ``offscreen_display`` (Xvfb when VTK needs X)."""

from orthofric.io.display import offscreen_display
from orthofric.io.fields import read_grid
from orthofric.io.pictures import render

__all__ = ["offscreen_display", "read_grid", "render"]
