"""The MuJoCo model of an insertion: the container as convex pieces, the insertor as a free body.

MuJoCo collides meshes as their convex hulls, so a container with a hole cannot be one mesh. It
is represented by one thin convex *slab* per convex piece of each of its planar faces: the piece
(coplanar triangles merged while their union stays convex) on the mesh surface, extruded into the
material by ``slab_thickness`` (its inner vertices are those of the part eroded by that amount,
:func:`pipeline.contacts.offset_faces`, so the slab's sides stay inside the material at convex
edges). Every slab's outer face lies on the mesh's own triangles, so the surface the insertor
meets is the mesh's, to the float32 precision MuJoCo stores mesh vertices in (relative 6e-8 of a
piece's size): the *surface error* reported is that bound. The insertor is one mesh when it is
convex (its hull is itself), else slabs in the same way.

Units are the pipeline's: metres, newtons, seconds, radians. The world frame is the container
frame. The insertor body's frame is the insertor frame moved to the schedule's reference point
``c`` (so the free joint's linear velocity is the velocity of ``c``); its inertial frame is at
the insertor's centre of mass.

Quasi-static motion. The insertor carries a fictitious mass (the physical one plays no part in
a quasi-static insertion) and a linear damping, an *admittance* ``C = diag(c I, c l^2 I)`` about
the reference point: an unbalanced wrench ``w`` moves the insertor at ``C^-1 w``
(``speed_per_newton`` = 1/c metres per second per newton; ``l`` the rotational length, by
default the schedule's ``torque_scale``, the length of its wrench metric). The mass is ``2 c dt``
(inertia ``2 c dt l^2``) so that the damping's time constant is two timesteps (explicit damping
is stable, and the motion follows the forces within a fraction of a millisecond); gravity is
zero. Contacts: ``mu`` from the schedule, elliptic friction cones, ``impratio`` 100 (friction far
harder than the normal direction: a sticking contact creeps at about 1e-4 of the sliding speed),
a constant impedance of 0.99 and a time constant of 50 timesteps (``solref = 0.005 1``). A
contact's stiffness then scales with the mass, so its force settles within ``(1 - d) tc^2 / 2 dt``
(1.25 ms) whatever the admittance, and penetrations stay around a nanometre at tens of newtons.
(A lower impedance at small penetrations makes contacts soft, and light contacts then took
longer than a trial to take their share of the load; a time constant of five steps let contacts
chatter on and off between steps.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, MeshError
from ..parts import Features, Part, extract_features

__all__ = ["SimulationOptions", "SimulationModel", "convex_pieces", "build_model", "require_mujoco", "set_admittance"]


@dataclass(frozen=True)
class SimulationOptions:
    """Settings of the MuJoCo harness (see the module docstring).

    Attributes
    ----------
    timestep : float
        Seconds (default 1e-4).
    duration : float
        Seconds per trial (default 0.05: 500 steps).
    speed_per_newton : float
        Translational admittance, m/s per N of unbalanced force, when a trial does not set its
        own (:meth:`trial_admittance`; default 1e-7).
    rotational_length : float or None
        ``l`` of the rotational admittance ``speed_per_newton / l^2`` (rad/s per N m), metres;
        None: the schedule's ``torque_scale``.
    contact_timeconst : float
        Contact time constant, in timesteps (default 50).
    impedance : float
        Contact impedance ``d`` (default 0.99).
    impratio : float
        Friction-to-normal impedance ratio (default 100).
    slab_thickness : float or None
        Metres the container's slabs reach into the material; None: 1e-4 m or a tenth of the
        insertor's smallest extent, whichever is smaller.
    ccd_tolerance : float
        MuJoCo's convex collision tolerance, metres (default 1e-12).
    solver_tolerance : float
        MuJoCo's constraint solver tolerance (default 1e-14, up to 1000 Newton iterations; with
        MuJoCo's 1e-8 a stiff admittance let a block rock on its corners, forces jumping tenfold).
    travel_fraction, min_travel, max_travel : float
        A trial's admittance is set so that the wrench it applies, were it all unbalanced, would
        move the insertor by ``travel_fraction`` (default 0.2) times the state's margin (the
        distance to the nearest other contact), between ``min_travel`` (1e-9 m) and
        ``max_travel`` (5e-7 m) metres (:meth:`trial_admittance`): the trial stays in its state.
    start_tolerance : float
        Metres: at the start of a trial a claimed contact may be open, and the insertor inside
        the container elsewhere, by at most this (default 1e-9); more makes the trial not
        meaningful.
    """

    timestep: float = 1e-4
    duration: float = 0.05
    speed_per_newton: float = 1e-7
    rotational_length: float | None = None
    contact_timeconst: float = 50.0
    impedance: float = 0.99
    impratio: float = 100.0
    slab_thickness: float | None = None
    ccd_tolerance: float = 1e-12
    solver_tolerance: float = 1e-14
    travel_fraction: float = 0.2
    min_travel: float = 1e-9
    max_travel: float = 5e-7
    start_tolerance: float = 1e-9

    def __post_init__(self):
        for name in ("timestep", "duration", "speed_per_newton", "contact_timeconst", "impratio", "ccd_tolerance",
                     "solver_tolerance",
                     "travel_fraction", "min_travel", "max_travel", "start_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"simulation option {name} must be a positive number; got {v!r}")
        for name in ("rotational_length", "slab_thickness"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"simulation option {name} must be a positive number or None; got {v!r}")
        if not 0.0 < self.impedance < 1.0:
            raise InputError(f"simulation option impedance must lie strictly between 0 and 1; got {self.impedance!r}")
        if self.contact_timeconst < 2.0:
            raise InputError(f"simulation option contact_timeconst must be at least 2 timesteps; got "
                             f"{self.contact_timeconst!r}")
        if self.min_travel > self.max_travel:
            raise InputError(f"simulation option min_travel ({self.min_travel}) exceeds max_travel ({self.max_travel})")
        if self.duration < 10 * self.timestep:
            raise InputError(f"simulation duration ({self.duration} s) must be at least ten timesteps "
                             f"({self.timestep} s)")

    @property
    def damping(self) -> float:
        """Translational damping ``c``, N s/m."""
        return 1.0 / self.speed_per_newton

    @property
    def mass(self) -> float:
        """The insertor's fictitious mass, kg (``2 c dt``)."""
        return 2.0 * self.damping * self.timestep

    def to_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out.update(damping=self.damping, mass=self.mass)
        return out

    def trial_admittance(self, margin: float, load: float) -> float:
        """``speed_per_newton`` of a trial (m/s per N) whose wrench has size ``load`` (newtons, in
        the schedule's dimensionless coordinates) at a state of margin ``margin`` (metres)."""
        travel = float(np.clip(self.travel_fraction * margin, self.min_travel, self.max_travel))
        return travel / (max(load, 1e-9) * self.duration)


@dataclass(frozen=True, eq=False)
class SimulationModel:
    """A compiled MuJoCo model of one insertion and what it was built from.

    Attributes
    ----------
    model : mujoco.MjModel
    insertor, container : Part
        The parts simulated (the container with its clearance).
    insertor_features, container_features : Features
    reference : ndarray, shape (3,)
        Insertor frame, metres: the body frame's origin and the point torques are taken about.
    rotational_length : float
        Metres.
    container_geoms : ndarray of int
        MuJoCo geom ids of the container slabs.
    geom_face : dict
        Container geom id -> container polygon face.
    insertor_geoms : ndarray of int
    pieces : dict
        ``{"container": n, "insertor": n, "insertor_convex": bool}``.
    slab_thickness : float
        Metres.
    surface_error : float
        Metres: how far the simulated surfaces can lie from the meshes' (float32 storage of each
        piece's vertices relative to its centre, bounded as 6e-8 times its size).
    options : SimulationOptions
    body : int
        The insertor's MuJoCo body id.
    com : ndarray, shape (3,)
        The insertor's centre of mass, insertor frame.
    planar : ndarray, shape (3, 3), or None
        For planar motion: the two slide axes and the hinge axis (rows, container frame).
    """

    model: object
    insertor: Part
    container: Part
    insertor_features: Features
    container_features: Features
    reference: np.ndarray
    rotational_length: float
    container_geoms: np.ndarray
    geom_face: dict
    insertor_geoms: np.ndarray
    pieces: dict
    slab_thickness: float
    surface_error: float
    options: SimulationOptions
    body: int
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    planar: np.ndarray | None = None

    def describe(self) -> dict:
        """What was simulated, for simulation.json."""
        return {"container_pieces": self.pieces["container"], "insertor_pieces": self.pieces["insertor"],
                "insertor_convex": self.pieces["insertor_convex"], "slab_thickness": self.slab_thickness,
                "surface_error": self.surface_error, "reference": self.reference.tolist(),
                "rotational_length": self.rotational_length, "options": self.options.to_dict(),
            "planar": None if self.planar is None else self.planar[2].tolist()}


MAX_PIECES = 20000
"""Most convex pieces a part may need (MuJoCo's broad phase and compilation grow with them)."""


def require_mujoco():
    """Import mujoco, or raise the error the CLI prints when the extra is missing."""
    try:
        import mujoco
    except ImportError as exc:  # the optional extra
        from ..errors import DependencyError

        raise DependencyError("pipeline simulate needs MuJoCo: pip install 'pipeline[sim]' (or pip install mujoco)") from exc
    return mujoco


def _convex_groups(points2d: np.ndarray, triangles: np.ndarray, max_triangles: int = 400) -> list:
    """Triangles of one planar face (indices into ``points2d``, shape (t, 3)) grouped into convex
    polygons: a group grows by an edge-adjacent triangle while the convex hull of the union has
    the union's area. Faces with more than ``max_triangles`` triangles keep one group per
    triangle (the greedy test is quadratic)."""
    t = triangles.shape[0]
    if t == 1 or t > max_triangles:
        return [[k] for k in range(t)]
    from scipy.spatial import ConvexHull

    def area(tri):
        a, b, c = points2d[tri]
        return 0.5 * abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    areas = np.array([area(tr) for tr in triangles])
    edge_tris = {}
    for k, tr in enumerate(triangles):
        for i in range(3):
            edge_tris.setdefault(frozenset((int(tr[i]), int(tr[(i + 1) % 3]))), []).append(k)
    neighbours = [set() for _ in range(t)]
    for ks in edge_tris.values():
        for a in ks:
            neighbours[a].update(k for k in ks if k != a)
    left, groups = set(range(t)), []
    scale = max(float(areas.sum()), 1e-300)
    while left:
        seed = min(left)
        group, total, verts = [seed], areas[seed], set(triangles[seed].tolist())
        left.discard(seed)
        frontier = sorted(neighbours[seed] & left)
        while frontier:
            k = frontier.pop(0)
            if k not in left:
                continue
            cand = verts | set(triangles[k].tolist())
            try:
                hull_area = ConvexHull(points2d[sorted(cand)]).volume
            except Exception:  # collinear points: qhull refuses
                continue
            if abs(hull_area - (total + areas[k])) <= 1e-9 * scale:
                group.append(k)
                total += areas[k]
                verts = cand
                left.discard(k)
                frontier.extend(sorted((neighbours[k] & left) - set(frontier)))
        groups.append(group)
    return groups


def convex_pieces(part: Part, features: Features, thickness: float) -> list:
    """Convex slabs covering a part's surface (see the module docstring).

    Returns
    -------
    list of (ndarray (k, 3), int)
        Each slab's vertices (part frame, metres: its outer polygon and the same polygon eroded
        by ``thickness``) and the polygon face it lies on.
    """
    from ..contacts import offset_faces

    from dataclasses import replace

    F = features.face_normals.shape[0]
    order = np.argsort(features.triangle_face, kind="stable")
    splits = np.flatnonzero(np.diff(features.triangle_face[order])) + 1
    groups = np.split(order, splits)
    # Which side of each face the material is on, by a point half a slab behind it (a mesh's
    # flipped or folded triangles have normals that say otherwise): a slab goes into the material
    # or, where neither side is (a fold of zero thickness), nowhere. The erosion that shapes the
    # slabs' inner sides uses the corrected normals too.
    mesh = part.trimesh()
    first = np.array([g[0] for g in groups], dtype=int)
    faces_of = features.triangle_face[first]
    centres = part.vertices[part.faces[first]].mean(axis=1)
    normals = features.face_normals[faces_of]
    behind = np.asarray(mesh.contains(centres - 0.5 * thickness * normals), dtype=bool)
    ahead = np.asarray(mesh.contains(centres + 0.5 * thickness * normals), dtype=bool)
    sign = np.ones(F)
    sign[faces_of[~behind & ahead]] = -1.0
    skip = set(faces_of[~behind & ~ahead].tolist())
    if (sign < 0).any():
        features = replace(features, face_normals=features.face_normals * sign[:, None],
                           face_offsets=features.face_offsets * sign)
    eroded, _ = offset_faces(part, features, np.full(F, float(thickness)))
    inner = eroded.vertices
    out = []
    for tris in groups:
        face = int(features.triangle_face[tris[0]])
        if face in skip:
            continue  # no material on either side: a fold, no slab
        n = features.face_normals[face]
        u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        T = part.faces[tris]
        used = np.unique(T)
        local = np.searchsorted(used, T)
        pts = part.vertices[used]
        for group in _convex_groups(np.column_stack([pts @ u, pts @ v]), local):
            idx = np.unique(T[group])
            outer = part.vertices[idx]
            deep = inner[idx]
            # Where the erosion did not carry a vertex behind the face (a vertex of faces that
            # disagree, as on a mesh folded onto itself), straight down the face normal.
            shallow = (deep - outer) @ n > -0.5 * thickness
            deep[shallow] = outer[shallow] - thickness * n
            out.append((np.vstack([outer, deep]), face))
    return out


def _is_convex(part: Part) -> bool:
    from scipy.spatial import ConvexHull

    hull = ConvexHull(part.vertices)
    volume = abs(float(part.trimesh().volume))
    return abs(hull.volume - volume) <= 1e-6 * hull.volume


def _fmt(points) -> str:
    return " ".join(f"{x:.17g}" for x in np.asarray(points, dtype=float).ravel())


def _quat(R) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def build_model(insertor: Part, container: Part, *, mu: float, reference=(0.0, 0.0, 0.0),
                torque_scale: float = 0.01, options: SimulationOptions = SimulationOptions(),
                insertor_features: Features | None = None, container_features: Features | None = None,
                planar=None) -> SimulationModel:
    """Compile the MuJoCo model of an insertion.

    Parameters
    ----------
    insertor, container : Part
        The container with its clearance (as the contact states saw it).
    mu : float
        Coulomb friction of every contact.
    reference : array-like, shape (3,)
        Insertor frame, metres: where the admittance is centred and torques are taken.
    torque_scale : float
        Metres: the rotational length when ``options.rotational_length`` is None.
    options : SimulationOptions
    planar : array-like, shape (3,), optional
        The normal (container frame) of a plane to keep the insertor's motion in: two slides in
        the plane and a hinge about the normal, at the reference point, instead of a free joint
        (planar analyses such as Whitney's two-point contact).

    Returns
    -------
    SimulationModel

    Raises
    ------
    MeshError
        When a part cannot be cut into convex pieces that MuJoCo compiles (names the part).
    """
    mujoco = require_mujoco()
    if not (isinstance(mu, (int, float)) and np.isfinite(mu) and mu >= 0):
        raise InputError(f"mu must be a finite nonnegative number; got {mu!r}")
    fi = insertor_features or extract_features(insertor)
    fc = container_features or extract_features(container)
    c = np.asarray(reference, dtype=float).reshape(3)
    extent = np.ptp(insertor.vertices, axis=0)
    thickness = options.slab_thickness or min(1e-4, 0.1 * float(extent[extent > 0].min()))
    length = options.rotational_length or float(torque_scale)
    opts = options
    tc = opts.contact_timeconst * opts.timestep
    contact = (f'friction="{mu:.17g} 0 0" condim="3" margin="0" solref="{tc:.17g} 1" '
               f'solimp="{opts.impedance:.17g} {opts.impedance:.17g} 0.001 0.5 2"')
    assets, world, body = [], [], []
    sizes = []
    try:
        cpieces = convex_pieces(container, fc, thickness)
    except Exception as exc:
        raise MeshError(f"{container.source or container.name}: cannot cut the container into convex slabs ({exc})") from exc
    if len(cpieces) > MAX_PIECES:
        raise MeshError(f"{container.source or container.name}: {len(cpieces)} convex slabs (its planar faces), more than "
                        f"the {MAX_PIECES} MuJoCo is given here; simulate a coarser mesh of the container")
    for k, (pts, face) in enumerate(cpieces):
        assets.append(f'<mesh name="c{k}" vertex="{_fmt(pts)}" inertia="shell"/>')
        world.append(f'<geom name="c{k}" type="mesh" mesh="c{k}" {contact} group="1"/>')
        sizes.append(float(np.ptp(pts, axis=0).max()))
    convex = _is_convex(insertor)
    if convex:
        ipieces = [(insertor.vertices, -1)]
    else:
        ithick = options.slab_thickness or min(1e-4, 0.1 * float(extent[extent > 0].min()))
        ipieces = convex_pieces(insertor, fi, ithick)
    for k, (pts, _) in enumerate(ipieces):
        assets.append(f'<mesh name="i{k}" vertex="{_fmt(pts - c)}" inertia="shell"/>')
        body.append(f'<geom name="i{k}" type="mesh" mesh="i{k}" {contact} mass="0" group="2"/>')
        sizes.append(float(np.ptp(pts, axis=0).max()))
    com = np.asarray(insertor.trimesh().center_mass, dtype=float)
    if planar is None:
        joints, normal = '<freejoint name="insertor"/>', None
    else:
        normal = np.asarray(planar, dtype=float).reshape(3)
        if not np.isfinite(normal).all() or np.linalg.norm(normal) == 0:
            raise InputError(f"planar must be a nonzero normal; got {planar!r}")
        normal = normal / np.linalg.norm(normal)
        e1 = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(normal, e1)
        joints = "".join(f'<joint name="{n}" type="{t}" axis="{_fmt(a)}"/>'
                         for n, t, a in (("x", "slide", e1), ("y", "slide", e2), ("w", "hinge", normal)))
    mass = opts.mass
    inertia = mass * length ** 2
    xml = f"""<mujoco model="insertion">
  <compiler angle="radian" boundmass="1e-12" boundinertia="1e-18"/>
  <option timestep="{opts.timestep:.17g}" gravity="0 0 0" cone="elliptic" impratio="{opts.impratio:.17g}"
          integrator="Euler" ccd_tolerance="{opts.ccd_tolerance:.17g}" ccd_iterations="200"
          tolerance="{opts.solver_tolerance:.17g}" iterations="1000">
    <flag eulerdamp="disable"/>
  </option>
  <asset>
    {chr(10).join(assets)}
  </asset>
  <worldbody>
    {chr(10).join(world)}
    <body name="insertor" pos="{_fmt(c)}">
      {joints}
      <inertial pos="{_fmt(com - c)}" mass="{mass:.17g}" diaginertia="{inertia:.17g} {inertia:.17g} {inertia:.17g}"/>
      {chr(10).join(body)}
    </body>
  </worldbody>
</mujoco>"""
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except Exception as exc:  # MuJoCo's compiler error
        raise MeshError(f"{container.source or container.name}: MuJoCo could not compile the convex pieces ({exc})") from exc
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(model.ngeom)]
    cgeoms = np.array([g for g, n in enumerate(names) if n.startswith("c")], dtype=int)
    igeoms = np.array([g for g, n in enumerate(names) if n.startswith("i")], dtype=int)
    geom_face = {int(g): int(cpieces[int(names[g][1:])][1]) for g in cgeoms}
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "insertor")
    sim = SimulationModel(model, insertor, container, fi, fc, c, length, cgeoms, geom_face, igeoms,
                          {"container": len(cpieces), "insertor": len(ipieces), "insertor_convex": convex},
                          float(thickness), float(6e-8 * max(sizes)), options, int(bid), com,
                          None if normal is None else np.array([e1, e2, normal]))
    set_admittance(sim, opts.speed_per_newton)
    return sim


def set_admittance(sim: SimulationModel, speed_per_newton: float) -> None:
    """Set the insertor's damping ``c = 1 / speed_per_newton`` (rotation ``c l^2``) and its
    fictitious mass ``2 c dt`` (inertia ``2 c dt l^2``) in the compiled model."""
    c = 1.0 / float(speed_per_newton)
    model, l, dt = sim.model, sim.rotational_length, sim.options.timestep
    if sim.planar is None:
        model.dof_damping[:3] = c
        model.dof_damping[3:6] = c * l ** 2
    else:
        model.dof_damping[:2] = c
        model.dof_damping[2] = c * l ** 2
    model.body_mass[sim.body] = 2.0 * c * dt
    model.body_inertia[sim.body] = 2.0 * c * dt * l ** 2
    # The constraint solver scales contact stiffness by inverse weights computed from the
    # masses at compile time: recompute them.
    import mujoco

    mujoco.mj_setConst(model, mujoco.MjData(model))
