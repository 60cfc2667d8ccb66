"""Your own problem: a problem description (TOML or dataclasses), a gmsh model with named
physical groups, and the general TFETI discretisation built from the two.

- :mod:`orthofric.model.problem`: Problem, Body, Dirichlet, Traction, Contact, SolverSettings,
  OutputSettings and ``read_problem`` (TOML); checks that need no mesh.
- :mod:`orthofric.model.mesh`: the mesh record read from gmsh (cells, bodies, facet groups),
  subdomains from a graph partitioner.
- :mod:`orthofric.model.discretise`: checks against the mesh, contact pairs, Dirichlet data and
  loads as the load case of the TFETI path (``orthofric.dual``).
- :mod:`orthofric.model.two_beams`: the paper's benchmark as one producer of this description.
- :mod:`orthofric.model.run`: solve and write the outputs (the ``orthofric`` command).
"""
