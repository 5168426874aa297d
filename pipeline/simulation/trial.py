"""One trial: the insertor at a pose, a constant wrench, and what MuJoCo makes of it.

:func:`run_trial` places the insertor (free body of :func:`pipeline.simulation.model.build_model`)
at a pose ``insertor2container``, applies a constant wrench (insertor frame, torques about the
schedule's reference point; turned into the world frame and moved to the centre of mass for
``xfrc_applied`` every sample, so it stays constant in the insertor frame), steps for
``options.duration`` and samples the body and its contacts every ``sample_every`` steps.

The observation (:class:`Observation`) relates MuJoCo's contacts to the *claimed* contacts of the
combination the trial is about: a MuJoCo contact belongs to a claimed one when it lies within the
claimed contact's radius of its current point (a tenth of the way to the next claimed point, at
most 2 % of the insertor's size) with a normal within 45 degrees of its normal; the others are
*new contacts*. :func:`classify` turns an observation into one outcome:

``not meaningful``  the start pose was not realised (a claimed contact open, or the insertor
                    inside the container elsewhere, at the start);
``excess force``    a contact force above ``f_max`` once settled (its mean over the second half);
``contact lost``    a claimed contact carried no force at the end, or opened (which are listed);
``rotated out``     the insertor turned by more than the trial's rotation limit;
``progress``        the reference point advanced along the insertion direction, in the second
                    half of the trial (the contacts settled), at a pace of at least the progress
                    threshold per trial;
``stuck``           none of these: it stayed where it was with its contacts held.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


from ..trajectory import Pose
from .model import SimulationModel

__all__ = ["Observation", "run_trial", "classify", "OUTCOMES"]

_COS45 = float(np.cos(np.pi / 4))
OUTCOMES = ("not meaningful", "excess force", "contact lost", "rotated out", "progress", "stuck")


@dataclass(frozen=True, eq=False)
class Observation:
    """What a trial showed.

    Attributes
    ----------
    realised : bool
        Whether the start pose had every claimed contact closed and nothing else inside.
    note : str
        Why not, when not realised.
    progress : float
        Metres the reference point moved along the insertion direction over the trial.
    speed : float
        Its speed along that direction over the second half of the trial, m/s.
    rotation : float
        Radians the insertor turned over the trial.
    held : tuple of bool
        Per claimed contact: carrying force (more than 1e-3 N, on average over the last fifth of
        the trial) at the end.
    contact_forces : tuple of float
        Per claimed contact: its largest normal force in the second half of the trial (once the
        contacts have settled), averaged over five samples, newtons.
    final_forces : tuple of float
        Per claimed contact: its mean normal force over the last fifth of the trial, newtons.
    largest_force : float
        The largest of those forces of any contact (claimed or new), newtons.
    new_contacts : tuple of dict
        Contacts that are not claimed ones, carrying force in the second half: ``point``
        (insertor frame, metres), ``normal`` (insertor frame), ``force`` (N, the largest, as
        for the claimed ones) and ``final_force`` (N, over the last fifth).
    penetration : float
        The deepest penetration MuJoCo reported during the trial, metres.
    blocked : float
        The mean normal force over the last fifth of the trial of the contacts (claimed or new)
        whose normal opposes the insertion direction by more than 60 degrees, newtons: the
        insertor rests on something ahead of it.
    end_pose : Pose
    final_contacts : tuple of dict
        MuJoCo's contacts at the last sample: ``point`` (insertor frame, metres), ``normal``
        (container frame, container into insertor) and ``force`` (N).
    settled_force : float
        The largest of the contacts' mean normal forces over the second half of the trial,
        newtons: what the excess-force outcome is judged on (the peaks of ``largest_force``
        include the load's step-to-step sharing among the soft contacts of a fast slide, and a
        loaded sliding contact's sawtooth; the mean over the second half is its quasi-static
        force).
    friction_ratio : tuple of float
        Per claimed contact: its friction force over its normal force, over the last fifth of
        the trial (0 when it carries no load).
    final_gaps : tuple of float
        Per claimed contact: its exact gap at the end pose (:func:`pipeline.realisation.exact_gap`:
        on the features, or on the smooth surfaces of revolution), metres; negative inside.
    groups : tuple of tuple of int
        Per claimed contact, the claimed contacts that are ends of one line contact with it
        (:func:`pipeline.contacts.revolution.line_contacts`; itself alone when none): judged
        together by :func:`classify`.
    slides : tuple of dict
        With predicted sliding directions (:func:`run_trial`), per claimed contact: ``along``,
        the speed of its point along that direction in its tangent plane (m/s; None for a
        static contact), and ``across``, the speed across it (all of it for a static one), over
        the second half of the trial.
    """

    realised: bool
    note: str
    progress: float
    speed: float
    rotation: float
    held: tuple
    contact_forces: tuple
    final_forces: tuple
    largest_force: float
    new_contacts: tuple
    penetration: float
    blocked: float
    end_pose: Pose
    final_contacts: tuple = ()
    slides: tuple = ()
    settled_force: float = 0.0
    friction_ratio: tuple = ()
    final_gaps: tuple = ()
    groups: tuple = ()

    def to_dict(self) -> dict:
        return {"realised": self.realised, "note": self.note, "progress": self.progress, "speed": self.speed,
                "rotation": self.rotation, "held": list(self.held), "contact_forces": list(self.contact_forces),
                "final_forces": list(self.final_forces), "largest_force": self.largest_force,
                "new_contacts": list(self.new_contacts), "penetration": self.penetration, "blocked": self.blocked,
                "slides": list(self.slides), "settled_force": self.settled_force,
                "friction_ratio": list(self.friction_ratio), "final_gaps": list(self.final_gaps),
                "groups": [list(g) for g in self.groups], "end_pose": self.end_pose.to_dict()}


def _quat(R):
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _place(sim: SimulationModel, data, R, p) -> None:
    """Put the insertor at rest at ``insertor2container = (R, p)`` (free or planar joints)."""
    import mujoco

    model, body = sim.model, sim.body
    data.qvel[:] = 0.0
    if sim.planar is None:
        data.qpos[:3] = R @ sim.reference + p
        data.qpos[3:7] = _quat(R)
    else:  # the body itself at the pose, the joints at zero, their axes in the body frame
        model.body_pos[body] = R @ sim.reference + p
        model.body_quat[body] = _quat(R)
        data.qpos[:] = 0.0
        for j in range(3):
            model.jnt_axis[j] = R.T @ sim.planar[j]
    mujoco.mj_forward(model, data)


def _claimed_geometry(sim: SimulationModel, claimed, R, p):
    """Per claimed contact: its current point and unit normal (container frame), the insertor at
    ``(R, p)``."""
    fi, fc = sim.insertor_features, sim.container_features
    pts, nrm = [], []
    for c in claimed:
        if c.geometry is not None:  # a rim against a surface of revolution
            from ..contacts.revolution import point_and_normal

            x, n = point_and_normal(c.kind, c.geometry, R, p)
            pts.append(x)
            nrm.append(n)
        elif c.kind == "vertex-face":
            pts.append(R @ fi.vertices[c.insertor] + p)
            nrm.append(fc.face_normals[c.container])
        elif c.kind == "face-vertex":
            pts.append(fc.vertices[c.container])
            nrm.append(-(R @ fi.face_normals[c.insertor]))
        else:
            a1, b1 = fi.vertices[fi.edges[c.insertor]] @ R.T + p
            a2, b2 = fc.vertices[fc.edges[c.container]]
            e, f, r = b1 - a1, b2 - a2, a1 - a2
            ee, ef, ff, re, rf = e @ e, e @ f, f @ f, r @ e, r @ f
            den = ee * ff - ef * ef
            u = np.clip((ef * rf - ff * re) / den, 0.0, 1.0) if den > 0 else 0.5
            pts.append(a1 + u * e)
            n = _cross3(e, f)
            norm = float(np.sqrt(n @ n))
            n = n / norm if norm > 0 else np.asarray(c.normal)
            nrm.append(n if n @ np.asarray(c.normal) >= 0 else -n)
    return np.array(pts).reshape(-1, 3), np.array(nrm).reshape(-1, 3)


def _cross3(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _radii(points: np.ndarray, size: float) -> np.ndarray:
    """Matching radius per claimed contact: a tenth of the way to the next distinct claimed
    point, at most 2 % of the insertor's size, at least a micrometre."""
    cap = 0.02 * size
    if points.shape[0] < 2:
        return np.full(points.shape[0], cap)
    d = np.linalg.norm(points[:, None] - points[None], axis=2)
    d[d <= 1e-6] = np.inf  # the same physical point (point_merge) is not a neighbour
    return np.clip(0.1 * d.min(axis=1), 1e-6, cap)


def _friction(is_insertor: np.ndarray, data) -> np.ndarray:
    """Per insertor-container contact (in the order of :func:`_contacts`), its friction force
    (world frame, newtons): elliptic cones, condim 3, so rows ``address + 1`` and ``+ 2`` of
    ``efc_force`` along the contact frame's two tangents. (Only its size and direction in the
    tangent plane are used, so MuJoCo's sign convention between the two geoms does not matter.)"""
    if data.ncon == 0:
        return np.zeros((0, 3))
    con = data.contact
    ins = is_insertor[np.asarray(con.geom1)] ^ is_insertor[np.asarray(con.geom2)]
    address = np.asarray(con.efc_address)
    frame = np.asarray(con.frame).reshape(-1, 3, 3)
    efc = np.asarray(data.efc_force)
    ok = (address >= 0) & (np.asarray(con.dim) >= 3)
    f = np.zeros((len(address), 2))
    f[ok] = np.stack([efc[address[ok] + 1], efc[address[ok] + 2]], axis=1)
    return (f[:, :1] * frame[:, 1] + f[:, 1:] * frame[:, 2])[ins]


def _contacts(is_insertor: np.ndarray, data):
    """MuJoCo's insertor-container contacts: positions (world), normals (container into
    insertor), normal forces (N) and distances (m). ``is_insertor``: per geom."""
    if data.ncon == 0:
        return _NONE
    con = data.contact
    g1 = np.asarray(con.geom1)
    first, second = is_insertor[g1], is_insertor[np.asarray(con.geom2)]
    ins = first ^ second
    normal = np.asarray(con.frame)[:, :3].copy()
    normal[first] *= -1  # MuJoCo's normal points from geom1 to geom2
    address = np.asarray(con.efc_address)
    force = np.where(address >= 0, np.asarray(data.efc_force)[np.maximum(address, 0)], 0.0)  # elliptic: normal first
    return np.asarray(con.pos)[ins], normal[ins], force[ins], np.asarray(con.dist)[ins]


_NONE = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))


def _owners(pos, nrm, cp, cn, radius, claimed, R, t, line_pairs) -> np.ndarray:
    """Per MuJoCo contact (``pos``, ``nrm``: container frame), the claimed contact it belongs to
    (-1: none): within the claimed contact's ``radius`` of its current point ``cp`` with a normal
    within 45 degrees of ``cn`` (module docstring), the insertor at ``(R, t)``."""
    dd = np.linalg.norm(pos[:, None] - cp[None], axis=2)
    align = nrm @ cn.T
    # A rim's contact is wherever round its circle it has moved (one pair of smooth
    # elements, pipeline.contacts.revolution): matched to the circle's nearest point.
    for j, k in enumerate(claimed):
        if k.geometry is not None and pos.shape[0]:
            from ..contacts.revolution import nearest_on_circle

            near, nn = nearest_on_circle(k.kind, k.geometry, R, t, pos)
            dd[:, j] = np.linalg.norm(pos - near, axis=1)
            align[:, j] = np.einsum("ij,ij->i", nrm, nn)
    for j, k in line_pairs:  # on the segment between two ends of one line: the nearer end's
        end0, along = cp[j], cp[k] - cp[j]
        frac = np.clip((pos - end0) @ along / max(along @ along, 1e-300), 0.0, 1.0)
        seg = np.linalg.norm(pos - (end0 + frac[:, None] * along), axis=1)
        nearer = np.where(frac <= 0.5, j, k)
        rows = np.flatnonzero(seg < dd[np.arange(pos.shape[0]), nearer])
        dd[rows, nearer[rows]] = seg[rows]
    score = np.where((dd <= radius[None]) & (align >= _COS45), dd - 1e-3 * radius[None] * align, np.inf)
    if not score.shape[0]:
        return np.zeros(0, dtype=int)
    best = np.argmin(score, axis=1)
    return np.where(np.isfinite(score[np.arange(pos.shape[0]), best]), best, -1)


def _settle(sim: SimulationModel, data, is_insertor, claimed, R, p, distance: float):
    """Bring the insertor onto its claimed contacts on the meshes: a start exact on the smooth
    surfaces of revolution can be up to the tessellation's deviation off the chordal meshes, more
    than a trial moves. A unit force towards the claimed contacts (minus their normals' sum) drives
    it, fast, until the contacts carry half of it or it has gone ``distance`` metres twice; the
    pose reached is returned (at rest). Returns ``(R, p)``."""
    import mujoco

    from .model import set_admittance

    if not claimed:
        return R, p
    _, cn = _claimed_geometry(sim, claimed, R, p)
    push = -cn.sum(axis=0)
    if np.linalg.norm(push) == 0:
        return R, p
    push /= np.linalg.norm(push)
    # Slowly (a hundredth of a micrometre per timestep), so that the soft contacts' force keeps
    # up and the settling does not overshoot into them; then the penetration the settling pressed
    # is taken back geometrically (a trial's admittance is a hundred times stiffer: 0.1 um of it
    # would start the trial against a 100 N spring).
    speed = 1e-4  # m/s per N while settling
    set_admittance(sim, speed)
    model, body = sim.model, sim.body
    steps = int(np.ceil(2 * distance / (speed * sim.options.timestep))) + 10
    data.xfrc_applied[body, :3] = push
    data.xfrc_applied[body, 3:] = 0.0
    for _ in range(0, steps, 5):
        mujoco.mj_step(model, data, nstep=5)
        _, nrm, frc, _ = _contacts(is_insertor, data)
        if frc.size and float(np.maximum(-(nrm @ push), 0.0) @ frc) >= 0.5:
            break
    data.xfrc_applied[body] = 0.0
    R1 = data.xmat[body].reshape(3, 3).copy()
    p1 = data.xpos[body] - R1 @ sim.reference
    _place(sim, data, R1, p1)
    return R1, _back_off(sim, data, is_insertor, R1, p1, push)


def _back_off(sim: SimulationModel, data, is_insertor, R, p, push, tol: float | None = None):
    """Move the insertor at ``(R, p)`` back along ``-push`` (unit) by the least distance that
    leaves no MuJoCo contact deeper than ``tol`` (default the model's surface error, at least
    1e-10 m), by bisection: it rests on the contacts it came onto, at their depth of touch. (Steps
    along the deepest contact's normal, as :func:`_push_out`, can lift a peg resting on a contact
    spread over many points, such as a cone on a cone, off all of them.) Returns the new ``p``
    (the insertor placed there)."""
    tol = max(1e-10, sim.surface_error) if tol is None else float(tol)

    def depth(t):
        _place(sim, data, R, p - t * push)
        _, _, _, dist = _contacts(is_insertor, data)
        return float(-dist.min()) if dist.size else 0.0

    d0 = depth(0.0)
    if d0 <= tol:
        _place(sim, data, R, p)
        return p
    lo, hi = 0.0, d0
    for _ in range(30):  # a contact whose normal is oblique to the push needs more than its depth
        if depth(hi) <= tol:
            break
        lo, hi = hi, 2.0 * hi
    else:
        _place(sim, data, R, p)
        return _push_out(sim, data, is_insertor, R, p)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if depth(mid) <= tol:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 0.05 * tol:
            break
    p = p - hi * push
    _place(sim, data, R, p)
    return p


def _push_out(sim: SimulationModel, data, is_insertor, R, p, limit: float = np.inf, factor: float = 1.0):
    """Move the insertor at ``(R, p)`` out of the container along its deepest contact's normal, by
    ``factor`` times the depth, up to three times, while the depth is at most ``limit`` metres.
    Returns the new ``p`` (the insertor placed there)."""
    for _ in range(3):
        _, nrm, _, dist = _contacts(is_insertor, data)
        if not dist.size or dist.min() >= 0 or -dist.min() > limit:
            break
        k = int(np.argmin(dist))
        p = p + nrm[k] * (-dist[k]) * factor
        _place(sim, data, R, p)
    return p


def run_trial(sim: SimulationModel, pose: Pose, wrench, claimed, insertion, *, sample_every: int = 5,
              realise_tol: float | None = None, speed_per_newton: float | None = None, slidings=None,
              separate: float = 0.0, groups=None, duration: float | None = None, hold=None) -> Observation:
    """Simulate the insertor starting at rest at ``pose`` under a constant ``wrench``.

    Parameters
    ----------
    sim : SimulationModel
    pose : Pose
        ``insertor2container`` at the start (a realised witness, :mod:`pipeline.realisation`).
    wrench : array-like, shape (6,)
        ``[F (N), M (N m)]`` in the insertor frame, torques about ``sim.reference``.
    claimed : sequence of ContactSpec
        The contacts the start pose closes.
    insertion : array-like, shape (3,)
        The insertion direction of the reference point, container frame (normalised here).
    sample_every : int
        Steps between samples.
    realise_tol : float, optional
        Metres: largest claimed gap, and deepest other penetration, accepted at the start (default
        ``options.start_tolerance``, or twice the model's surface error when that is larger).
    separate : float
        Metres: a start that overlaps the container's mesh by up to this much (a pose exact on
        the smooth surfaces of revolution, :mod:`pipeline.contacts.revolution`, against their
        chordal meshes) is first moved out along the overlapping contacts' normals (up to three
        steps); 0: the pose as given.
    speed_per_newton : float, optional
        The trial's admittance (:meth:`SimulationOptions.trial_admittance`); default the options'.
    slidings : sequence of (3,) or None, optional
        Per claimed contact, the sliding direction the schedule predicts (insertor frame; None:
        static): the observation then says how each contact's point moved relative to it over
        the second half (``Observation.slides``).
    groups : sequence of tuple of int, optional
        Per claimed contact, the ends of one line contact it belongs to (default: each alone).
        A MuJoCo contact on the segment between two ends (within the matching radius, normal
        within 45 degrees) belongs to the nearer end: a point-contact simulator puts a line's
        load where the meshes' chords meet, anywhere along it.
    duration : float, optional
        Seconds (default ``options.duration``): a recovery's slide (:mod:`pipeline.recovery`)
        runs longer than a trial of a state.
    hold : (ndarray (3, 3), float) or None, optional
        An orientation the robot holds (container frame) and the rotational stiffness (N m / rad)
        it holds it with, on top of ``wrench``: a torque ``-k sin(theta) e`` for the rotation
        ``theta e`` from it (a recovery's level step); None: the wrench alone.

    Returns
    -------
    Observation
    """
    import mujoco

    from ..realisation import exact_gap

    from .model import set_admittance

    model, opts = sim.model, sim.options
    set_admittance(sim, speed_per_newton or opts.speed_per_newton)
    # At the start, MuJoCo's float32 mesh vertices can put the insertor inside by up to the
    # surface error: that much is not a failed realisation.
    tol = realise_tol if realise_tol is not None else max(opts.start_tolerance, 2.0 * sim.surface_error)
    u = np.asarray(insertion, dtype=float)
    u = u / np.linalg.norm(u) if np.linalg.norm(u) > 0 else u
    w = np.asarray(wrench, dtype=float).reshape(6)
    claimed = list(claimed)
    fi, fc = sim.insertor_features, sim.container_features
    size = float(np.ptp(sim.insertor.vertices, axis=0).max())
    data = mujoco.MjData(model)
    R0, p0 = pose.rotation, pose.translation
    c = sim.reference
    body = sim.body
    is_insertor = np.zeros(model.ngeom, dtype=bool)
    is_insertor[sim.insertor_geoms] = True
    _place(sim, data, R0, p0)
    if separate > 0:
        p0 = _push_out(sim, data, is_insertor, R0, p0, limit=separate, factor=1.05)
        R0, p0 = _settle(sim, data, is_insertor, claimed, R0, p0, separate)
        pose = Pose(R0, p0)
        set_admittance(sim, speed_per_newton or opts.speed_per_newton)
    note = ""
    gaps = [abs(exact_gap(k, pose, fi, fc)) for k in claimed]
    if gaps and max(gaps) > tol:
        note = f"a claimed contact is {max(gaps):.3g} m open at the start"
    pos, nrm, frc, dist = _contacts(is_insertor, data)
    if not note and dist.size and dist.min() < -tol:
        note = f"the insertor is {-dist.min():.3g} m inside the container at the start"
    span = float(duration) if duration is not None else opts.duration
    n_samples = max(1, int(round(span / opts.timestep)) // sample_every)
    K = len(claimed)
    half, last = n_samples // 2, max(1, n_samples // 5)
    half_pose = (data.xmat[body].reshape(3, 3).copy(), data.xpos[body].copy())
    deepest = float(max(0.0, -dist.min())) if dist.size else 0.0
    # Second half of the trial, per sample: the claimed contacts' forces, and the new ones' by
    # place (insertor frame, rounded to a hundredth of the insertor's size).
    claimed_forces = np.zeros((n_samples - half, K))
    claimed_friction = np.zeros((n_samples - half, K, 3))
    new_forces, new_where = {}, {}
    blocked = np.zeros(n_samples - half)
    positions = np.empty((n_samples + 1, 3))
    positions[0] = data.xpos[body]
    radius = None
    geometry = None  # the claimed contacts' points and normals at the last sample, and the pose
    step_forces, step_count = np.zeros(K), 0  # claimed forces summed over the second half's steps
    last_pairs, last_claims = np.zeros((0, 2), dtype=int), []  # the last sample's contacts, (contact, owner)
    groups = tuple(tuple(int(x) for x in g) for g in groups) if groups is not None else tuple((j,) for j in range(K))
    line_pairs = sorted({(g[a], g[b]) for g in groups for a in range(len(g)) for b in range(a + 1, len(g))})
    for s in range(n_samples):
        # The body's pose as MuJoCo last computed it (with its contacts): xpos, xmat.
        R = data.xmat[body].reshape(3, 3)
        F = R @ w[:3]
        data.xfrc_applied[body, :3] = F
        data.xfrc_applied[body, 3:] = R @ w[3:] + _cross3(data.xpos[body] - data.xipos[body], F)
        if hold is not None:
            E = R @ hold[0].T
            data.xfrc_applied[body, 3:] -= hold[1] * 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0],
                                                                     E[1, 0] - E[0, 1]])
        if s < half or not K or sample_every == 1:
            mujoco.mj_step(model, data, nstep=sample_every)
        else:
            # In the second half every step's claimed forces count towards the settled force
            # (a loaded sliding contact's sawtooth, below, is not read right one step in five).
            for _ in range(sample_every - 1):
                mujoco.mj_step(model, data)
                if geometry is None:
                    continue
                step_count += 1
                if data.ncon == 0:
                    continue
                con = data.contact
                pairs = con.geom
                if pairs.shape == last_pairs.shape and np.array_equal(pairs, last_pairs):
                    # The same contacts as at the last sample (the common case): their owners
                    # (elliptic cones: a contact's normal force is its first row's).
                    force, address = data.efc_force, con.efc_address
                    for q, o in last_claims:
                        if address[q] >= 0:
                            step_forces[o] += force[address[q]]
                else:
                    pos, nrm, frc, _ = _contacts(is_insertor, data)
                    own = _owners(pos, nrm, *geometry[:2], radius, claimed, *geometry[2:], line_pairs)
                    keep = own >= 0
                    step_forces += np.bincount(own[keep], weights=frc[keep], minlength=K)
            mujoco.mj_step(model, data)
        positions[s + 1] = data.xpos[body]
        if s + 1 == half:
            half_pose = (data.xmat[body].reshape(3, 3).copy(), data.xpos[body].copy())
        pos, nrm, frc, dist = _contacts(is_insertor, data)
        if not dist.size:
            if s >= half and geometry is not None:
                step_count += 1  # a step without contact: no force
            continue
        deepest = max(deepest, float(-dist.min()))
        if s < half:
            continue
        i = s - half
        R = data.xmat[body].reshape(3, 3)
        t = data.xpos[body] - R @ c  # the insertor frame's origin, as MuJoCo computed it
        owner = np.full(pos.shape[0], -1)
        if K:
            cp, cn = _claimed_geometry(sim, claimed, R, t)
            if radius is None:
                radius = _radii(cp, size)
            owner = _owners(pos, nrm, cp, cn, radius, claimed, R, t, line_pairs)
            geometry = (cp, cn, R, t)
            # Every MuJoCo contact's owner (-1: not the insertor's, or no claimed one), for the
            # steps until the next sample.
            last_pairs = data.contact.geom.copy()
            last_owner = np.full(data.ncon, -1)
            last_owner[np.flatnonzero(is_insertor[last_pairs[:, 0]] ^ is_insertor[last_pairs[:, 1]])] = owner
            last_claims = [(int(q), int(last_owner[q])) for q in np.flatnonzero(last_owner >= 0)]
            claimed_forces[i] = np.bincount(owner[owner >= 0], weights=frc[owner >= 0], minlength=K)
            step_forces += claimed_forces[i]
            step_count += 1
            fr = _friction(is_insertor, data)
            for q in np.flatnonzero(owner >= 0):
                claimed_friction[i, owner[q]] += fr[q]
        blocked[i] = float(frc[(nrm @ u) <= -0.5].sum())
        for q in np.flatnonzero((owner < 0) & (frc > 1e-6)):
            x_ins = R.T @ (pos[q] - t)
            key = tuple(np.round(x_ins / max(1e-6, 0.01 * size)).astype(int))
            new_forces.setdefault(key, np.zeros(n_samples - half))[i] += frc[q]
            new_where[key] = (x_ins, R.T @ nrm[q])
    # Forces as the quasi-static analysis means them: settled (second half), and smoothed over five
    # samples (soft contacts sliding fast share their load unevenly from step to step).
    def smooth(series):
        k = min(5, series.shape[0])
        return np.convolve(series, np.ones(k) / k, mode="valid") if series.size else np.zeros(1)

    peaks = np.array([smooth(claimed_forces[:, j]).max() for j in range(K)]) if K else np.zeros(0)
    final = claimed_forces[-last:].mean(axis=0) if K else np.zeros(0)
    tangential = np.linalg.norm(claimed_friction[-last:].mean(axis=0), axis=1) if K else np.zeros(0)
    friction_ratio = tuple(float(t_ / f_) if f_ > 1e-6 else 0.0 for t_, f_ in zip(tangential, final))
    new, new_keys = [], []
    for key, series in new_forces.items():
        if series[-last:].mean() > 1e-3 or smooth(series).max() > 1e-2:
            new_keys.append(key)
            x_ins, n_ins = new_where[key]
            new.append({"point": x_ins.tolist(), "normal": n_ins.tolist(), "force": float(smooth(series).max()),
                        "final_force": float(series[-last:].mean())})
    largest = max([float(peaks.max()) if K else 0.0] + [c["force"] for c in new])
    # The settled force: each contact's mean over the second half of the trial (the contacts
    # settled). Not the last fifth's: a soft contact sliding under a large load can run a
    # sawtooth (its force ramping up over about 80 steps with the contact's time constant,
    # dropping for a step, ramping again), whose mean over the second half is the quasi-static
    # force (within 0.3 % on the AGH square's entry) while a window of about one period reads
    # it up to 7 % off, by phase. The settled force of a line contact is its ends' mean (the
    # model's limit is per end; where along the line the simulator puts the load is not the
    # model's to say).
    mean_half = step_forces / step_count if step_count else np.zeros(K)
    settled = max([max(float(mean_half[list(g)].mean()) for g in groups) if K else 0.0]
                  + [float(new_forces[key].mean()) for key in new_keys])
    mujoco.mj_kinematics(model, data)  # the end pose (the samples lag one step, all alike)
    R1 = data.xmat[body].reshape(3, 3).copy()
    end = Pose(R1, data.xpos[body] - R1 @ c)
    from scipy.spatial.transform import Rotation

    rotation = float(np.linalg.norm(Rotation.from_matrix(R1 @ R0.T).as_rotvec()))
    progress = float((positions[-1] - positions[0]) @ u) if u.size else 0.0
    speed = float((positions[-1] - positions[half]) @ u) / (span * (n_samples - half) / n_samples)
    f_hold = 1e-3  # newtons: a claimed contact that ends with less is lost
    held = tuple(bool(final[j] > f_hold) for j in range(K))
    finals = tuple({"point": (R1.T @ (x - end.translation)).tolist(), "normal": n.tolist(), "force": float(f)}
                   for x, n, f in zip(pos, nrm, frc))
    slides = ()
    if slidings is not None and K:
        # How each claimed contact's point (the insertor's material point there) moved over the
        # second half, in its tangent plane: along the predicted sliding direction and across.
        Rh, ph = half_pose
        th = ph - Rh @ c
        second = span * (n_samples - half) / n_samples
        cp_end, cn_end = _claimed_geometry(sim, claimed, R1, end.translation)
        out = []
        for j, m in enumerate(slidings):
            x_ins = R1.T @ (cp_end[j] - end.translation)
            d = (R1 @ x_ins + end.translation) - (Rh @ x_ins + th)
            n = cn_end[j]
            tang = d - (d @ n) * n
            if m is None:
                out.append({"along": None, "across": float(np.linalg.norm(tang)) / second})
                continue
            mw = R1 @ np.asarray(m, dtype=float)
            mw = mw - (mw @ n) * n
            mw /= max(np.linalg.norm(mw), 1e-300)
            along = float(tang @ mw)
            out.append({"along": along / second, "across": float(np.linalg.norm(tang - along * mw)) / second})
        slides = tuple(out)
    final_gaps = tuple(float(exact_gap(k, end, fi, fc)) for k in claimed)
    return Observation(not note, note, progress, speed, rotation, held, tuple(peaks.tolist()),
                       tuple(final.tolist()), largest, tuple(new), deepest, float(blocked[-last:].mean()), end, finals,
                       slides, settled, friction_ratio, final_gaps, groups)


def classify(obs: Observation, *, f_max: float | None, progress_threshold: float, rotation_limit: float,
             duration: float, closure: float = 0.0) -> dict:
    """The outcome of a trial (module docstring) with its evidence.

    Parameters
    ----------
    obs : Observation
    f_max : float or None
        Newtons; None: no excess-force outcome.
    progress_threshold : float
        Metres along the insertion direction over a trial, at the pace of its second half
        (``speed * duration >= progress_threshold``): the first half lets the contacts settle.
    rotation_limit : float
        Radians.
    duration : float
        Seconds, the trial's.
    closure : float
        Metres: an end of a line contact (``obs.groups``) that carries no force is still held
        while the line carries force and the end's exact gap at the end is within this (the
        point's resolution); a contact alone is held only by its force.

    Returns
    -------
    dict
        ``outcome`` (one of :data:`OUTCOMES`), ``lost`` (indices of the claimed contacts that
        were not held), ``excess`` (bool), ``new_contacts`` (count), ``rotated`` (bool),
        ``advanced`` (bool: progress, whatever else happened).
    """
    groups = obs.groups or tuple((j,) for j in range(len(obs.held)))
    gaps = obs.final_gaps or (np.inf,) * len(obs.held)
    lost = []
    for j, h in enumerate(obs.held):
        g = groups[j]
        if h:
            continue
        if len(g) > 1 and any(obs.held[k] for k in g) and gaps[j] <= closure:
            continue  # an end of a line that carries its load elsewhere along it, still closed
        lost.append(j)
    excess = f_max is not None and obs.settled_force > f_max * (1.0 + 1e-3)
    rotated = obs.rotation > rotation_limit
    # Advancing in the second half of the trial, when the contacts have settled (a settling move
    # of a few penetration widths does not count).
    advanced = obs.speed * duration >= progress_threshold
    if not obs.realised:
        outcome = "not meaningful"
    elif excess:
        outcome = "excess force"
    elif lost:
        outcome = "contact lost"
    elif rotated:
        outcome = "rotated out"
    elif advanced:
        outcome = "progress"
    else:
        outcome = "stuck"
    return {"outcome": outcome, "lost": lost, "excess": bool(excess), "new_contacts": len(obs.new_contacts),
            "rotated": bool(rotated), "advanced": bool(advanced)}
