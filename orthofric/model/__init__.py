"""Your own problem: a problem description (TOML or dataclasses), a gmsh model with named
physical groups, and the general TFETI discretisation built from the two.

- :mod:`orthofric.model.problem`: Problem, Body, Dirichlet, Traction, Contact, SolverSettings,
  OutputSettings and ``read_problem`` (TOML); checks that need no mesh.
- :mod:`orthofric.model.mesh`: the mesh record read from gmsh (cells, bodies, facet groups),
  subdomains from a graph partitioner.
- :mod:`orthofric.model.discretise`: checks against the mesh, contact pairs, Dirichlet data and
  loads as the load case of the TFETI path (``orthofric.feti.dual``).

The paper's benchmark is one producer of this description
(:mod:`orthofric.benchmarks.two_beams.problem`); :mod:`orthofric.run` solves a model and
writes its outputs (the ``orthofric`` command).
"""
