"""orthofric against the peer, dolfinx_contact (Nitsche, Newton, GAMG), on the same meshes
(issue 21 item 4). Not a test.

Scenes: the two beams at levels 1-2 (examples/two_beams, its gmsh path: two_beams.geo with
k = level), examples/punch and refinements of its punch.geo (mesh size h = 0.2 / n, as
orthofric.benchmarks.refined makes them; n = 4 is the example itself), and the Hertz cylinder on
a block (``orthofric.benchmarks.hertz``: its default slice, plane stress). Each with isotropic
Coulomb friction (``--friction``; the peer has no orthotropic law) and frictionless. The default
scenes took 30 minutes on the shared 2-core machine, two-beam level 2's peer runs 10 of them.

Each solve runs in a process of its own, with OMP/OpenBLAS threads 1 and one MPI rank:

- orthofric (this interpreter, ``--worker orthofric``): the problem file with its contact law
  replaced, solved at each ``--rtols`` and at ``--tight-rtol`` (its own reference);
- the peer (``/usr/bin/python3`` with ``PYTHONPATH=<prefix>/python`` only, ``--worker peer``):
  the same mesh (exported from orthofric's gmsh reader with the bodies' nodes duplicated at a
  shared interface), the same materials, Dirichlet data (strong, lifted) and tractions;
  unbiased Nitsche contact (θ = 1, γ = ``--peer-gamma`` · E_max, quadrature degree 5) with
  ray-tracing search and a search radius of one contact facet diameter (``--peer-radius``),
  Newton with CG + GAMG (the demo's settings; LU on the Hertz slice, ``PEER_PETSC``) to
  ‖r_k‖ ≤ ``--peer-tight`` ‖r_0‖. The Dirichlet rows and columns are cleared after the
  peer's contact assembly, which writes into them where a clamped face meets the contact
  surface (the two beams; CG + GAMG breaks down otherwise). Every Newton
  iterate is recorded: stopping at a residual tolerance t returns the first iterate with
  ‖r_k‖/‖r_0‖ ≤ t, so one tight run gives the peer's whole tolerance series (time to that
  iterate; the time of the recording itself is not counted).

The peer's own demo searches by closest-point projection; on the punch (the slab's top is
larger than the punch's bottom) that gives a converged answer far off in the punch reaction (31 %
here, 28 % in an earlier hand run): ``--closest-point-check`` runs that search once more on the
first punch scene with Coulomb and reports the difference.

Errors, each against the method's own tight solution: ``err_u`` = max over nodes ‖u - u*‖ /
max ‖u*‖ (orthofric's measure, issue 9) and the relative error of the reaction of the loaded
group (the punch's top; the lower beam's clamp; the cylinder's top). The difference between the two
discretisations is that of the tight solutions: the reaction and max ‖u‖. Time: set-up +
solve inside the worker (orthofric: ``discretise`` after the gmsh read, K⁺ and dual set-up,
solve; the peer: mesh, spaces, contact search and data, solver set-up, Newton; its form JIT
compilation is reported apart, ``jit_s``). Memory: the worker's peak RSS.

Writes ``<out>/benchmark_peer.json`` and ``<out>/benchmark_peer.png`` and prints a table (and
the time of each to err_u 1e-3 and 1e-6); ``--report JSON`` redoes both from an earlier run. When
the peer is not built (``scripts/build_peer.sh``) it says so and runs orthofric alone.

    .venv/bin/python studies/benchmark_peer.py --out output/benchmarks/peer
    .venv/bin/python studies/benchmark_peer.py --scenes beams1 punch4 --out /tmp/peer
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
PEER_PREFIX = Path(os.environ.get("PEER_PREFIX", ROOT / ".peer"))
PEER_PYTHON = "/usr/bin/python3"  # the interpreter Debian's dolfinx (and so the peer) is for
THREADS = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                            "BLIS_NUM_THREADS")}
LAWS = ("coulomb", "frictionless")
PEER_PETSC = {"hertz": {"ksp_type": "preonly", "pc_type": "lu", "ksp_norm_type": "none"}}
"""The peer's linear solver where its demo's CG + GAMG fails: on the one-element-thick Hertz
slice CG needs 600-900 iterations per Newton step and then stops at its 10,000 (Coulomb)."""


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", nargs="+",
                        default=["punch4", "beams1", "hertz", "punch6", "punch8", "beams2"],
                        help="beams<level>, punch<n> (h = 0.2/n; 4 is examples/punch), hertz")
    parser.add_argument("--laws", nargs="+", default=list(LAWS), choices=LAWS)
    parser.add_argument("--friction", type=float, default=0.3, help="isotropic Coulomb F")
    parser.add_argument("--rtols", type=float, nargs="+", default=[1e-2, 1e-3, 1e-4, 1e-5, 1e-6])
    parser.add_argument("--tight-rtol", type=float, default=1e-8)
    parser.add_argument("--peer-tight", type=float, default=1e-10,
                        help="the peer's Newton stops at ||r|| <= this * ||r_0||")
    parser.add_argument("--peer-max-it", type=int, default=60)
    parser.add_argument("--peer-gamma", type=float, default=10.0)
    parser.add_argument("--peer-radius", type=float, default=None,
                        help="ray-tracing search radius (m); default one contact facet diameter")
    parser.add_argument("--closest-point-check", action=argparse.BooleanOptionalAction,
                        default=True)
    parser.add_argument("--dofs-per-subdomain", type=int, default=5000,
                        help="orthofric subdomains of the refined punch (benchmarks.refined)")
    parser.add_argument("--no-peer", action="store_true", help="run orthofric alone")
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument("--report", metavar="JSON",
                        help="only the table and figure of an earlier run's benchmark_peer.json")
    parser.add_argument("--worker", choices=["orthofric", "peer"], help=argparse.SUPPRESS)
    parser.add_argument("--spec", help=argparse.SUPPRESS)
    parser.add_argument("--out", default="output/benchmarks/peer")
    return parser.parse_args(argv)


# ---- the peer's availability ---------------------------------------------------------------
def peer_status(prefix: Path = PEER_PREFIX) -> tuple[bool, str]:
    """Whether the peer imports from ``prefix`` (in a process of its own), and why not."""
    if not (prefix / "python" / "dolfinx_contact").is_dir():
        return False, (f"the peer (dolfinx_contact) is not built: no {prefix / 'python'}; "
                       f"run scripts/build_peer.sh (PEER_SRC: its source), or set PEER_PREFIX")
    proc = subprocess.run([PEER_PYTHON, "-c", "import dolfinx_contact.cpp"], cwd="/",
                          env=_peer_env(prefix), capture_output=True, text=True)
    if proc.returncode != 0:
        return False, (f"the peer in {prefix} does not import: {proc.stderr.strip()[-500:]}; "
                       f"rebuild it with scripts/build_peer.sh")
    return True, f"dolfinx_contact from {prefix / 'python'}"


def _peer_env(prefix: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return dict(env, PYTHONPATH=str(prefix / "python"), **THREADS)


# ---- scenes ----------------------------------------------------------------------------------
def scene_problem(name: str, folder: Path, dofs_per_subdomain: int) -> tuple[Path, str]:
    """The problem file of scene ``name`` (made in ``folder`` when it is a variant) and the
    Dirichlet group whose reaction is compared."""
    if m := re.fullmatch(r"beams(\d+)", name):
        folder.mkdir(parents=True, exist_ok=True)
        geo, count = re.subn(r"^k = \d+;", f"k = {int(m[1])};",
                             (EXAMPLES / "two_beams" / "two_beams.geo").read_text(), flags=re.M)
        if count != 1:
            raise ValueError("two_beams.geo: expected one line 'k = ...;' to set the level")
        (folder / "two_beams.geo").write_text(geo)
        (folder / "problem.toml").write_text((EXAMPLES / "two_beams" / "problem.toml").read_text())
        return folder / "problem.toml", "lower_x0"
    if m := re.fullmatch(r"punch(\d+)", name):
        if int(m[1]) == 4:
            return EXAMPLES / "punch" / "problem.toml", "punch_top"
        from orthofric.benchmarks.refined import refined_punch

        return refined_punch(folder, int(m[1]), dofs_per_subdomain)[0], "punch_top"
    if name == "hertz":
        return hertz_problem_file(folder), "cylinder_top"
    raise ValueError(f"--scenes: unknown scene {name!r}; expected beams<level>, punch<n>, hertz")


def hertz_problem_file(folder: Path) -> Path:
    """The Hertz slice of ``orthofric.benchmarks.hertz`` (default HertzMesh, plane stress,
    δ by ``approach``) as a problem file in ``folder``: the data of its ``hertz_problem``."""
    try:
        from orthofric.benchmarks.hertz.mesh import HertzMesh
        from orthofric.benchmarks.hertz.problem import STEEL, approach
    except ImportError as exc:
        raise FileNotFoundError(f"scene hertz: no orthofric.benchmarks.hertz ({exc})") from None
    mesh = HertzMesh()
    msh = mesh.write(folder / "hertz.msh")
    E, nu = STEEL
    text = f"""[mesh]
file = "{msh.name}"

[[body]]
group = "cylinder"
E = {E!r}
nu = {nu!r}

[[body]]
group = "block"
E = {E!r}
nu = {nu!r}

[[dirichlet]]
group = "block_bottom"

[[dirichlet]]
group = "cylinder_top"
value = [0.0, 0.0, {-approach(mesh, "stress")!r}]

[[contact]]
slave = "cylinder_contact"
master = "block_contact"
law = "frictionless"
"""
    (folder / "problem.toml").write_text(text)
    return folder / "problem.toml"


def with_law(problem, law: str, friction: float, rtol: float | None = None):
    """The problem with every contact's law set to ``law`` (isotropic ``friction`` for
    Coulomb) and, when given, solver.rtol."""
    from dataclasses import replace

    contacts = tuple(replace(c, law=law, friction=friction if law != "frictionless" else 0.0)
                     for c in problem.contacts)
    solver = problem.solver if rtol is None else replace(problem.solver, rtol=rtol)
    return replace(problem, contacts=contacts, solver=solver)


def export_mesh(problem_path: Path, path: Path) -> dict:
    """The problem's mesh and data for the peer: orthofric's gmsh read, each body on nodes of
    its own (a shared interface is duplicated), facets of each surface group by body; written
    to ``path`` (.npz). Returns the peer's problem spec (groups by tag)."""
    from mpi4py import MPI

    from orthofric.model.mesh import read_gmsh
    from orthofric.model.problem import read_problem

    problem = read_problem(problem_path)
    model = read_gmsh(problem.mesh, MPI.COMM_SELF)
    points, cells, cell_body, node_maps = [], [], [], []
    offset = 0
    for b, body in enumerate(problem.bodies):
        own = model.cells[model.group_cells[model.group(body.group, 3, "body").label]]
        nodes = np.unique(own)
        local = np.full(len(model.points), -1, dtype=np.int64)
        local[nodes] = offset + np.arange(len(nodes))
        points.append(model.points[nodes])
        cells.append(local[own])
        cell_body.append(np.full(len(own), b, dtype=np.int32))
        node_maps.append(local)
        offset += len(nodes)
    surfaces = [d.group for d in problem.dirichlet] + [t.group for t in problem.tractions]
    surfaces += [g for c in problem.contacts for g in c.groups]
    facets, facet_tag, tags = [], [], {}
    for g in dict.fromkeys(surfaces):
        label = model.group(g, 2, "surface").label
        for b, local in enumerate(node_maps):
            f = local[model.group_facets[label]]
            f = f[np.all(f >= 0, axis=1)]
            if len(f):
                tag = tags.setdefault(f"{label}@{b}", len(tags) + 1)
                facets.append(f)
                facet_tag.append(np.full(len(f), tag, dtype=np.int32))
    np.savez(path, points=np.concatenate(points), cells=np.concatenate(cells),
             cell_body=np.concatenate(cell_body), facets=np.concatenate(facets),
             facet_tag=np.concatenate(facet_tag))

    def tag_of(g, body: int | None = None) -> list[int]:
        label = model.group(g, 2, "surface").label
        return [t for k, t in tags.items() if k.split("@")[0] == label
                and (body is None or k.endswith(f"@{body}"))]

    pairs = []
    for c in problem.contacts:
        if c.group is not None:  # shared surface: lower body's side against the other's
            sides = [t for b in range(len(problem.bodies)) for t in tag_of(c.group, b)]
            if len(sides) != 2:
                raise ValueError(f"contact {c.group!r}: expected two bodies' sides, "
                                 f"got {len(sides)}")
            pairs.append(sides)
        else:
            pairs.append([tag_of(c.slave)[0], tag_of(c.master)[0]])
    if any(d.components != ("x", "y", "z") for d in problem.dirichlet):
        raise ValueError("the peer scene supports Dirichlet data on all components only")
    if any(t.value is None for t in problem.tractions):
        raise ValueError("the peer scene supports traction vectors only (no pressure)")
    return dict(
        mesh=str(path), cell_type=model.cell_type,
        bodies=[dict(E=b.E, nu=b.nu) for b in problem.bodies],
        dirichlet={str(d.group): dict(tags=tag_of(d.group), value=list(d.value))
                   for d in problem.dirichlet},
        tractions=[dict(tags=tag_of(t.group), value=list(t.value)) for t in problem.tractions],
        pairs=pairs)


# ---- workers (each in a process of its own) -------------------------------------------------
def peak_rss_gb() -> float:
    """This process's peak resident memory (GB, 1e9 bytes)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9


def orthofric_worker(spec: dict) -> dict:
    """Solve the problem of ``spec`` with orthofric at spec['rtol'] (one rtol per process, so
    that the peak RSS is the run's); u goes to spec['u'] (.npy) for the errors."""
    from mpi4py import MPI

    from orthofric.model.discretise import discretise
    from orthofric.model.mesh import read_gmsh
    from orthofric.model.problem import read_problem
    from orthofric.post import as_field, displacement_maxima, reactions
    from orthofric.run import solve_model

    comm = MPI.COMM_WORLD
    problem = with_law(read_problem(spec["problem"]), spec["law"], spec["friction"], spec["rtol"])
    t0 = time.perf_counter()
    gmsh_model = read_gmsh(problem.mesh, comm)
    t1 = time.perf_counter()
    model = discretise(problem, comm, model=gmsh_model)
    t2 = time.perf_counter()
    run, u, setup = solve_model(model, comm, monitor=False)
    t3 = time.perf_counter()
    field = as_field(u, comm)
    values = field.values[field.owned]
    np.save(spec["u"], values)
    res = run.result
    return dict(gmsh_s=t1 - t0, discretise_s=t2 - t1, setup_s=setup, solve_s=t3 - t2 - setup,
                time_s=t3 - t1, f_applications=res.hessian_multiplications,
                fixed_point_steps=res.steps, converged=bool(res.converged),
                primal_dofs=run.dual.counts["primal"], subdomains=run.dual.counts["subdomains"],
                reactions=reactions(model, run), max_norm_u=float(
                    displacement_maxima(values)["max_norm_u_mm"] / 1e3),
                peak_rss_gb=peak_rss_gb())


def peer_worker(spec: dict) -> dict:
    """Solve the spec's problem with dolfinx_contact (serial); record every Newton iterate.
    Imports nothing of orthofric."""
    from mpi4py import MPI
    from petsc4py import PETSc

    import basix.ufl
    import dolfinx
    import dolfinx.fem.petsc as fpetsc
    import dolfinx_contact
    import ufl
    from dolfinx.io import distribute_entity_data
    from dolfinx.mesh import meshtags_from_entities
    from dolfinx_contact.cpp import ContactMode
    from dolfinx_contact.general_contact.contact_problem import ContactProblem, FrictionLaw
    from dolfinx_contact.helpers import epsilon, rigid_motions_nullspace_subdomains, sigma_func

    comm = MPI.COMM_WORLD
    data = np.load(spec["mesh"])
    t0 = time.perf_counter()
    cell = spec["cell_type"]
    domain = ufl.Mesh(basix.ufl.element("Lagrange", cell, 1, shape=(3,)))
    cells = data["cells"].astype(np.int64)
    mesh = dolfinx.mesh.create_mesh(comm, cells, data["points"], domain)
    tdim = 3
    ents, vals = distribute_entity_data(mesh, tdim, cells, data["cell_body"])
    mesh.topology.create_connectivity(tdim, 0)
    ct = meshtags_from_entities(mesh, tdim, dolfinx.graph.adjacencylist(ents),
                                vals.astype(np.int32))
    mesh.topology.create_entities(tdim - 1)
    ents, vals = distribute_entity_data(mesh, tdim - 1, data["facets"].astype(np.int64),
                                        data["facet_tag"])
    mesh.topology.create_connectivity(tdim - 1, tdim)
    ft = meshtags_from_entities(mesh, tdim - 1, dolfinx.graph.adjacencylist(ents),
                                vals.astype(np.int32))

    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    u, du = dolfinx.fem.Function(V), dolfinx.fem.Function(V)
    v, w = ufl.TestFunction(V), ufl.TrialFunction(V)
    dx = ufl.Measure("dx", domain=mesh, subdomain_data=ct)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=ft)
    Q = dolfinx.fem.functionspace(mesh, ("DG", 0))
    mu0, lmbda0, fric = (dolfinx.fem.Function(Q) for _ in range(3))
    for b, body in enumerate(spec["bodies"]):
        e, nu = body["E"], body["nu"]
        where = ct.find(b)
        mu0.x.array[where] = e / (2 * (1 + nu))
        lmbda0.x.array[where] = e * nu / ((1 + nu) * (1 - 2 * nu))
    fric.x.array[:] = spec["friction"]
    sigma = sigma_func(mu0, lmbda0)
    F = ufl.inner(sigma(u), epsilon(v)) * dx
    for t in spec["tractions"]:
        g = dolfinx.fem.Constant(mesh, np.array(t["value"], dtype=float))
        for tag in t["tags"]:
            F -= ufl.inner(g, v) * ds(tag)
    bcs, group_dofs = [], {}
    for name, d in spec["dirichlet"].items():
        facets = np.concatenate([ft.find(tag) for tag in d["tags"]])
        dofs = dolfinx.fem.locate_dofs_topological(V, tdim - 1, facets)
        group_dofs[name] = dofs
        bcs.append(dolfinx.fem.dirichletbc(np.array(d["value"], dtype=float), dofs, V))
    F = ufl.replace(F, {u: u + du})
    J = ufl.derivative(F, du, w)
    tj = time.perf_counter()
    F_compiled, J_compiled = dolfinx.fem.form(F), dolfinx.fem.form(J)
    jit = time.perf_counter() - tj

    pairs = spec["pairs"]
    tags = [t for p in pairs for t in p]
    surfaces = dolfinx.graph.adjacencylist(np.array(tags, dtype=np.int32),
                                           np.array([0, len(tags)], dtype=np.int32))
    contact = [(2 * i, 2 * i + 1) for i in range(len(pairs))]
    contact += [(2 * i + 1, 2 * i) for i in range(len(pairs))]
    mode = ContactMode.Raytracing if spec["search"] == "raytracing" else ContactMode.ClosestPoint
    radius = spec["radius"]
    if radius is None:  # one contact facet diameter
        facets = np.concatenate([ft.find(t) for t in tags])
        radius = float(np.max(dolfinx.cpp.mesh.h(mesh._cpp_object, tdim - 1, facets)))
    problem = ContactProblem([ft], surfaces, contact, mesh, 5, [mode] * len(contact),
                             search_radius=np.float64(radius if mode == ContactMode.Raytracing
                                                      else -1.0))
    law = {"coulomb": FrictionLaw.Coulomb, "frictionless": FrictionLaw.Frictionless}[spec["law"]]
    e_max = max(b["E"] for b in spec["bodies"])
    problem.generate_contact_data(law, V, {"u": u, "du": du, "mu": mu0, "lambda": lmbda0,
                                           "fric": fric}, e_max * spec["gamma"], 1.0)

    def compute_coefficients(x, coeffs):
        n = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
        du.x.array[:n] = x.array_r[:n]
        du.x.scatter_forward()
        problem.update_contact_data(du)

    def compute_residual(x, b, coeffs):
        b.zeroEntries()
        b.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        problem.assemble_vector(b, V)
        fpetsc.assemble_vector(b, F_compiled)
        fpetsc.apply_lifting(b, [J_compiled], bcs=[bcs], x0=[x], alpha=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fpetsc.set_bc(b, bcs, x, -1.0)

    bc_rows = np.unique(np.concatenate([bc.dof_indices()[0] for bc in bcs])).astype(np.int32)

    def compute_jacobian(x, a_mat, coeffs):
        a_mat.zeroEntries()
        problem.assemble_matrix(a_mat, V)
        fpetsc.assemble_matrix(a_mat, J_compiled, bcs=bcs)
        a_mat.assemble()
        # The contact terms are added to every row, a Dirichlet dof's too where a clamped face
        # meets the contact surface (the two beams): clear those rows and columns again, or
        # CG + GAMG breaks down (DIVERGED_INDEFINITE_PC). Serial: local = global numbers.
        a_mat.zeroRowsColumns(bc_rows, 1.0)

    a_mat = problem.create_matrix(J_compiled)
    b = fpetsc.create_vector(F_compiled)
    reaction_vec = fpetsc.create_vector(F_compiled)
    records: list[dict] = []
    iterates: list[np.ndarray] = []
    clock = dict(hooks=0.0, r0=None)

    def record(residual: float, krylov: int) -> bool:
        """The iterate's reaction (the full residual at the group's dofs, before any BC),
        max ‖u‖ and time; True when the tight tolerance is met."""
        th = time.perf_counter()
        reaction_vec.zeroEntries()
        problem.assemble_vector(reaction_vec, V)
        fpetsc.assemble_vector(reaction_vec, F_compiled)
        reaction_vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        r = reaction_vec.array_r.reshape(-1, 3)
        react = {k: r[dofs].sum(axis=0).tolist() for k, dofs in group_dofs.items()}
        n_own = V.dofmap.index_map.size_local
        values = du.x.array.reshape(-1, 3)[:n_own].copy()
        iterates.append(values)
        if clock["r0"] is None:
            clock["r0"] = residual
        records.append(dict(iteration=len(records), time_s=th - t0 - clock["hooks"],
                            residual=residual, residual_ratio=residual / clock["r0"],
                            krylov=krylov, reactions=react,
                            max_norm_u=float(np.linalg.norm(values, axis=1).max())))
        clock["hooks"] += time.perf_counter() - th
        return residual <= spec["tight"] * clock["r0"]

    class RecordingNewton(dolfinx_contact.NewtonSolver):
        def _check_convergence(self, r):
            residual = r.norm(PETSc.NormType.NORM_2)
            return residual, record(residual, self.krylov_solver.getIterationNumber())

    newton = RecordingNewton(comm, a_mat, b, problem.coeffs)
    newton.set_residual(compute_residual)
    newton.set_jacobian(compute_jacobian)
    newton.set_coefficients(compute_coefficients)
    null_space = rigid_motions_nullspace_subdomains(V, ct, np.unique(ct.values),
                                                    num_domains=len(np.unique(ct.values)))
    newton.A.setNearNullSpace(null_space)
    newton.set_newton_options(dict(relaxation_parameter=1.0, atol=np.inf, rtol=np.inf,
                                   convergence_criterion="residual", max_it=spec["max_it"],
                                   error_on_nonconvergence=False))
    newton.set_krylov_options({  # the peer's demo_nitsche_unbiased settings
        "matptap_via": "scalable", "ksp_type": "cg", "ksp_rtol": 1e-10, "ksp_atol": 1e-10,
        "pc_type": "gamg", "pc_mg_cycles": 1, "mg_levels_ksp_type": "chebyshev",
        "mg_levels_pc_type": "jacobi", "pc_gamg_type": "agg", "pc_gamg_coarse_eq_limit": 1000,
        "pc_gamg_agg_nsmooths": 1, "pc_gamg_threshold": 0.015, "pc_gamg_square_graph": 2,
        "pc_gamg_reuse_interpolation": True, "ksp_norm_type": "unpreconditioned",
        **spec.get("petsc", {})})
    setup = time.perf_counter() - t0 - jit
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):  # its Newton prints every iteration
        iterations, converged = newton.solve(du)
    total = time.perf_counter() - t0 - clock["hooks"]
    ref = iterates[-1]
    scale = np.linalg.norm(ref, axis=1).max()
    for rec, values in zip(records, iterates, strict=True):
        rec["time_s"] -= jit
        rec["err_u"] = float(np.linalg.norm(values - ref, axis=1).max() / scale)
    n_dofs = V.dofmap.index_map.size_global * V.dofmap.index_map_bs
    return dict(setup_s=setup, jit_s=jit, time_s=total - jit, newton_iterations=iterations,
                krylov_iterations=newton.krylov_iterations, converged=bool(converged),
                dofs=n_dofs, radius=radius if mode == ContactMode.Raytracing else None,
                search=spec["search"], iterates=records, reactions=records[-1]["reactions"],
                max_norm_u=records[-1]["max_norm_u"], peak_rss_gb=peak_rss_gb())


# ---- the parent: runs, errors, table, figure -------------------------------------------------
def _worker(cmd: list[str], env: dict, spec: dict, folder: Path, name: str) -> dict:
    """Run a worker on ``spec`` in a process of its own; its result (or the error)."""
    folder.mkdir(parents=True, exist_ok=True)
    spec_path, out_path = folder / f"{name}.spec.json", folder / f"{name}.out.json"
    spec_path.write_text(json.dumps(dict(spec, result=str(out_path))))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd + [str(Path(__file__).resolve()), "--worker", spec["worker"],
                                 "--spec", str(spec_path)], env=env, capture_output=True,
                          text=True, cwd=folder)
    if proc.returncode != 0 or not out_path.is_file():
        return dict(error=(proc.stderr or proc.stdout).strip()[-2000:])
    result = json.loads(out_path.read_text())
    result["process_s"] = time.perf_counter() - t0
    return result


def run_orthofric(problem: Path, law: str, args, folder: Path) -> dict:
    """orthofric at each rtol and the tight one, each in its own process; errors against the
    tight solution."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), **THREADS)
    runs = {}
    for rtol in sorted({*args.rtols, args.tight_rtol}, reverse=True):
        spec = dict(worker="orthofric", problem=str(problem), law=law, friction=args.friction,
                    rtol=rtol, u=str(folder / f"u_{law}_{rtol:g}.npy"))
        runs[rtol] = _worker([sys.executable], env, spec, folder, f"orthofric_{law}_{rtol:g}")
        print(f"    orthofric {law} rtol {rtol:g}: " + (
            f"{runs[rtol]['time_s']:.2f} s, {runs[rtol]['f_applications']} F"
            if "error" not in runs[rtol] else "FAILED " + runs[rtol]["error"][-300:]), flush=True)
    tight = runs[args.tight_rtol]
    if "error" in tight:
        return dict(error=tight["error"], runs={f"{k:g}": v for k, v in runs.items()})
    ref = np.load(folder / f"u_{law}_{args.tight_rtol:g}.npy")
    scale = np.linalg.norm(ref, axis=1).max()
    for rtol, r in runs.items():
        if "error" not in r:
            u = np.load(folder / f"u_{law}_{rtol:g}.npy")
            r["err_u"] = float(np.linalg.norm(u - ref, axis=1).max() / scale)
    return dict(runs={f"{k:g}": v for k, v in runs.items()}, tight=args.tight_rtol)


def run_peer(spec: dict, law: str, args, folder: Path, search: str = "raytracing") -> dict:
    spec = dict(spec, worker="peer", law=law, friction=args.friction if law == "coulomb" else 0.0,
                gamma=args.peer_gamma, radius=args.peer_radius, search=search,
                tight=args.peer_tight, max_it=args.peer_max_it)
    r = _worker([PEER_PYTHON], _peer_env(PEER_PREFIX), spec, folder, f"peer_{law}_{search}")
    print(f"    peer {law} ({search}): " + (
        f"{r['time_s']:.2f} s, {r['newton_iterations']} Newton, {r['krylov_iterations']} CG"
        if "error" not in r else "FAILED " + r["error"][-600:]), flush=True)
    return r


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def summarise(scene: dict, law: str, group: str, args) -> dict:
    """The tolerance series of both methods (time, err_u, reaction error), the discretisation
    difference, memory."""
    res = scene[law]
    rows = []
    o = res["orthofric"]
    if "error" not in o:
        tight = o["runs"][f"{o['tight']:g}"]
        r_ref = tight["reactions"][group][2]
        for key, r in o["runs"].items():
            if "error" in r:
                continue
            rows.append(dict(method="orthofric", tol=float(key), time_s=r["time_s"],
                             err_u=r["err_u"], err_reaction=_rel(r["reactions"][group][2], r_ref),
                             work=r["f_applications"], peak_rss_gb=r["peak_rss_gb"]))
    p = res.get("peer")
    if p and "error" not in p:
        r_ref = p["reactions"][group][2]
        for tol in sorted({*args.rtols, args.peer_tight}, reverse=True):
            hit = next((it for it in p["iterates"] if it["residual_ratio"] <= tol), None)
            if hit is None:
                continue
            rows.append(dict(method="peer", tol=tol, time_s=hit["time_s"], err_u=hit["err_u"],
                             err_reaction=_rel(hit["reactions"][group][2], r_ref),
                             work=hit["iteration"], peak_rss_gb=p["peak_rss_gb"]))
    diff = None
    if "error" not in o and p and "error" not in p:
        tight = o["runs"][f"{o['tight']:g}"]
        diff = dict(reaction_orthofric=tight["reactions"][group][2],
                    reaction_peer=p["reactions"][group][2],
                    reaction=_rel(p["reactions"][group][2], tight["reactions"][group][2]),
                    max_u_orthofric=tight["max_norm_u"], max_u_peer=p["max_norm_u"],
                    max_u=_rel(p["max_norm_u"], tight["max_norm_u"]))
    return dict(rows=rows, discretisation_difference=diff, time_to=time_to(rows))


ERROR_TARGETS = (1e-3, 1e-6)
"""err_u at which the two are compared (issue 21: >= 10x faster at 1e-3, >= 3x at 1e-6)."""


def time_to(rows: list[dict]) -> dict:
    """Per err_u target: each method's time at its loosest tolerance that reached it (what a
    user who knew the error would choose; orthofric: its rtol, the peer: its Newton residual
    tolerance), and the peer's time over orthofric's."""
    out = {}
    for target in ERROR_TARGETS:
        best = {}
        for m in ("orthofric", "peer"):
            hits = [r for r in rows if r["method"] == m and r["err_u"] <= target]
            best[m] = max(hits, key=lambda r: r["tol"])["time_s"] if hits else None
        ratio = (best["peer"] / best["orthofric"] if best["peer"] and best["orthofric"]
                 else None)
        out[f"{target:g}"] = dict(best, peer_over_orthofric=ratio)
    return out


def benchmark(args) -> dict:
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    have_peer, why = (False, "--no-peer") if args.no_peer else peer_status()
    print(("peer: " if have_peer else "PEER ABSENT: ") + why + (
        "" if have_peer else "; running orthofric alone"), flush=True)
    result = dict(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), machine=os.uname()[1],
                  cores=os.cpu_count(), peer=dict(available=have_peer, status=why),
                  note="2-core machine shared with other engineers; one rank, 1 BLAS thread "
                  "each; load: 1-minute load average before/after each scene",
                  friction=args.friction, scenes={})
    with tempfile.TemporaryDirectory(prefix="benchmark_peer_") as tmp:
        for name in args.scenes:
            folder = out / name
            try:
                problem, group = scene_problem(name, Path(tmp) / name, args.dofs_per_subdomain)
            except (FileNotFoundError, ValueError) as exc:
                print(f"scene {name}: skipped ({exc})", flush=True)
                result["scenes"][name] = dict(skipped=str(exc))
                continue
            scene = dict(problem=str(problem), reaction_group=group,
                         load_before=os.getloadavg()[0])
            print(f"scene {name} ({problem}), reaction of {group}:", flush=True)
            spec = None
            if have_peer:
                folder.mkdir(parents=True, exist_ok=True)
                spec = export_mesh(problem, folder / "mesh.npz")
            for law in args.laws:
                scene[law] = dict(orthofric=run_orthofric(problem, law, args, folder))
                if spec is not None:
                    scene[law]["peer"] = run_peer(dict(spec, petsc=PEER_PETSC.get(name, {})),
                                                  law, args, folder)
                scene[law].update(summarise(scene, law, group, args))
            if (spec is not None and args.closest_point_check and name.startswith("punch")
                    and "coulomb" in args.laws and "closest_point" not in result):
                cp = run_peer(dict(spec, petsc=PEER_PETSC.get(name, {})), "coulomb", args,
                              folder, search="closest_point")
                ray = scene["coulomb"].get("peer", {})
                if "error" not in cp and "error" not in ray:
                    result["closest_point"] = dict(
                        scene=name, reaction_closest_point=cp["reactions"][group][2],
                        reaction_raytracing=ray["reactions"][group][2],
                        difference=_rel(cp["reactions"][group][2], ray["reactions"][group][2]),
                        newton_iterations=cp["newton_iterations"])
            scene["load_after"] = os.getloadavg()[0]
            result["scenes"][name] = scene
            (out / "benchmark_peer.json").write_text(json.dumps(result, indent=1))
    return result


def table(result: dict) -> str:
    """Markdown: per scene and law, each method at each tolerance."""
    lines = ["| scene | law | method | dofs | tol | time s | err_u | err reaction | "
             "F mults / Newton its | peak RSS GB |", "|---|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for name, scene in result["scenes"].items():
        if "skipped" in scene:
            notes.append(f"{name}: skipped ({scene['skipped']})")
            continue
        for law in LAWS:
            if law not in scene:
                continue
            o, p = scene[law]["orthofric"], scene[law].get("peer")
            dofs = {"orthofric": next((r.get("primal_dofs") for r in o.get("runs", {}).values()
                                       if "primal_dofs" in r), "-"),
                    "peer": p.get("dofs", "-") if p else "-"}
            shown = set()
            for row in scene[law]["rows"]:
                if row["method"] == "peer" and row["work"] in shown:
                    continue  # a looser tolerance already stopped at this Newton iterate
                shown.add(row["work"] if row["method"] == "peer" else None)
                lines.append(f"| {name} | {law} | {row['method']} | {dofs[row['method']]} | "
                             f"{row['tol']:.0e} | {row['time_s']:.2f} | {row['err_u']:.1e} | "
                             f"{row['err_reaction']:.1e} | {row['work']} | "
                             f"{row['peak_rss_gb']:.2f} |")
            for who, r in (("orthofric", o), ("peer", p)):
                if r and "error" in r:
                    notes.append(f"{name} {law} {who} failed: {r['error'][-300:]}")
            for target, t in scene[law].get("time_to", {}).items():
                if t["peer_over_orthofric"]:
                    notes.append(f"{name} {law}: to err_u {target}: orthofric "
                                 f"{t['orthofric']:.2f} s, peer {t['peer']:.2f} s "
                                 f"(peer/orthofric {t['peer_over_orthofric']:.1f}x)")
            d = scene[law]["discretisation_difference"]
            if d:
                notes.append(f"{name} {law}: the two discretisations differ by "
                             f"{d['reaction']:.1%} in the reaction of {scene['reaction_group']} "
                             f"({d['reaction_orthofric']:.4g} N against "
                             f"{d['reaction_peer']:.4g} N) and {d['max_u']:.1%} in max|u| "
                             f"({d['max_u_orthofric'] * 1e3:.5g} against "
                             f"{d['max_u_peer'] * 1e3:.5g} mm)")
    if "closest_point" in result:
        c = result["closest_point"]
        notes.append(f"peer's closest-point search ({c['scene']}, Coulomb): reaction "
                     f"{c['reaction_closest_point']:.4g} N against {c['reaction_raytracing']:.4g}"
                     f" N by ray tracing with a search radius ({c['difference']:.1%} off)")
    for name, opts in PEER_PETSC.items():
        if name in result["scenes"] and "skipped" not in result["scenes"][name]:
            notes.append(f"{name}: the peer's linear solver {opts} (CG + GAMG fails there)")
    if not result["peer"]["available"]:
        notes.append(f"PEER ABSENT: {result['peer']['status']}")
    return "\n".join(lines + [""] + [f"- {n}" for n in notes])


ERROR_FLOOR = 1e-10
"""Where an error of 0 (the tight run itself, or a Newton iterate equal to it) is drawn."""


def plot(result: dict, path: Path) -> None:
    """Wall time against the error against the method's own tight solution, one column per
    scene: err_u (top) and the reaction's error (bottom); a vertical line marks the two
    discretisations' difference in max ‖u‖ (top) and in the reaction (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = {k: v for k, v in result["scenes"].items() if "skipped" not in v}
    if not scenes:
        return
    fig, axes = plt.subplots(2, len(scenes), figsize=(3.6 * len(scenes), 6.6), squeeze=False)
    colours = {"orthofric": "tab:blue", "peer": "tab:orange"}
    measures = (("err_u", "max_u", "err_u"), ("err_reaction", "reaction", "reaction error"))
    for col, (name, scene) in enumerate(scenes.items()):
        for row, (key, diff_key, label) in enumerate(measures):
            ax = axes[row][col]
            for law, style in (("coulomb", "-o"), ("frictionless", "--s")):
                if law not in scene:
                    continue
                for method in ("orthofric", "peer"):
                    rows = sorted((r for r in scene[law]["rows"] if r["method"] == method),
                                  key=lambda r: -r["tol"])
                    if rows:
                        ax.loglog([max(r[key], ERROR_FLOOR) for r in rows],
                                  [r["time_s"] for r in rows], style, color=colours[method],
                                  label=f"{method} {law}", ms=4, lw=1)
                d = scene[law]["discretisation_difference"]
                if d and d[diff_key] > 1e-8:  # max|u| of the punch and Hertz is prescribed
                    ax.axvline(d[diff_key], color="grey", lw=1,
                               ls=":" if law == "coulomb" else "-.")
            ax.axvline(ERROR_FLOOR, color="black", lw=0.5)
            ax.grid(True, which="major", alpha=0.3)
            ax.set_xlabel(f"{label} against own tight solution", fontsize=8)
            ax.tick_params(labelsize=7)
        dofs = next((r.get("primal_dofs") for law in LAWS if law in scene
                     for r in scene[law]["orthofric"].get("runs", {}).values()
                     if "primal_dofs" in r), "?")
        axes[0][col].set_title(f"{name} ({dofs} primal dofs)", fontsize=9)
    for row in range(2):
        axes[row][0].set_ylabel("time s (set-up + solve, 1 rank)", fontsize=8)
    axes[0][0].legend(fontsize=6)
    fig.suptitle(f"orthofric against dolfinx_contact, {result['date']}, 2-core machine shared "
                 f"with other jobs. Grey: the discretisations' difference (top: max|u|, bottom: "
                 f"reaction; dotted Coulomb, dash-dot frictionless). Error 0 drawn at "
                 f"{ERROR_FLOOR:g} (black line)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    if args.worker:
        spec = json.loads(Path(args.spec).read_text())
        result = (orthofric_worker if args.worker == "orthofric" else peer_worker)(spec)
        Path(spec["result"]).write_text(json.dumps(result))
        return 0
    if args.report:
        result = json.loads(Path(args.report).read_text())
        for scene in result["scenes"].values():
            for law in LAWS:
                if law in scene:
                    scene[law].update(summarise(scene, law, scene["reaction_group"], args))
        out = Path(args.report).parent
    else:
        result = benchmark(args)
        out = Path(args.out)
    (out / "benchmark_peer.json").write_text(json.dumps(result, indent=1))
    if not args.no_plot:
        plot(result, out / "benchmark_peer.png")
    print(table(result))
    print(f"wrote {out / 'benchmark_peer.json'}" + ("" if args.no_plot else
                                                     f", {out / 'benchmark_peer.png'}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
