"""Hertz line contact (K. L. Johnson, Contact Mechanics, 1985, §4.2) and the Cattaneo–Mindlin
tangential load (§7.1): a half-cylinder on a block as a slice one hexahedron thick, with the
closed forms it is checked against.

- ``closed_form``: ``effective_modulus``, ``effective_radius``, ``HertzLine`` (a, p0, p(x)),
  ``CattaneoMindlin`` (c, q(x));
- ``mesh``: ``HertzMesh(R, a, n, ...)`` and its ``write(path)`` (a .msh for
  ``model.mesh.read_gmsh``; node-matching contact, or ``matching=False``);
- ``problem``: ``hertz_problem(mesh_file, mesh, plane, friction, delta, shift)`` (the
  ``Problem``; ``hertz_problem_data`` its TOML tables), ``johnson(mesh, P, plane)``;
- ``profile``: ``ContactProfile.from_fields(contact_fields, t)``: p(x), q(x), P, Q, a, fit;
- ``study``: ``run_hertz(mesh, out, plane, friction)``: one run against Johnson
  (``studies/hertz.py`` runs the series).
"""
