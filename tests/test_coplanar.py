"""Face-on-face states of planar facets (pipeline.contacts.coplanar): checked against the overlap
polygon of the two faces computed by manifold3d's 2-D booleans at each witness."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import contact_horizon
from pipeline.contacts import contact_states, perturbed_pose
from pipeline.testing import configured_pair, pair_config

manifold3d = pytest.importorskip("manifold3d")
ROOT = Path(__file__).resolve().parent.parent


def _pentagonal_config(tmp_path):
    spec = importlib.util.spec_from_file_location("make_pentagonal_peg", ROOT / "meshes" / "make_pentagonal_peg.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    peg, block = module.pentagonal_pair()
    return pair_config(tmp_path, peg, block, "pent", "trajectory: {mode: auto, depth: 0.008}\n")


def _crossing(a, b, c, d):
    """The crossing of the lines ab and cd in the plane (2-D points)."""
    M = np.array([b - a, c - d]).T
    u = np.linalg.solve(M, c - a)
    return a + u[0] * (b - a)


def test_a_peg_landing_beside_the_opening_has_face_states_whose_members_are_the_overlap_vertices(tmp_path):
    """A pentagonal peg over a sharp-rimmed pentagonal hole (20 um clearance, a 40 um box): the
    entry's point-contact states are all below the resolution (the tilt times the overlap), so
    before the face states the entry had none and a plain push stalled on the top face for six
    random errors in ten. Now the end face lands flat on the top face in states whose members
    are exactly the vertices of the overlap of the two faces at the witness (computed here by
    manifold3d's polygon intersection), one state at least per corner of the peg, all with the
    top face's normal; inside the hole (faces overlapping at the nominal pose) there are none."""
    s = configured_pair(_pentagonal_config(tmp_path))
    h = contact_horizon(s.cfg, s.con, s.ins, s.traj)
    entry, inside = s.cps[0], s.cps[-1]
    states = contact_states(s.ins, s.wide, entry, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                            horizon=h)
    flat = {tuple(m) for f in states.stats["coplanar"]["faces"] for m in f["states"]}
    top = 12e-3
    # The top face beside the widened opening: the square less the hole's rim pentagon (mm).
    V = s.wide.vertices
    rim = V[(np.abs(V[:, 2] - top) < 1e-9) & (np.linalg.norm(V[:, :2], axis=1) < 10e-3)][:, :2] * 1e3
    assert len(rim) == 5
    hole = manifold3d.CrossSection.hull_points(rim.tolist())
    face = manifold3d.CrossSection.square((40.0, 40.0), True) - hole
    end = [c for c in states.combinations if c.contacts in flat
           and all(states.candidates[i].normal[2] > 1 - 1e-9 for i in c.contacts)]
    corners = set()
    for combo in end:
        P = perturbed_pose(entry.pose, combo.witness)
        peg = P.apply(s.ins.vertices)
        low = peg[peg[:, 2] < peg[:, 2].min() + 1e-9]  # the end face's corners (and its centre)
        bottom = low[np.linalg.norm(low[:, :2] - P.translation[:2], axis=1) > 1e-3]
        assert len(bottom) == 5 and np.ptp(low[:, 2]) < 1e-10  # flat
        assert abs(bottom[:, 2].min() - top) < 1e-9  # on the top face
        overlap = face ^ manifold3d.CrossSection.hull_points((bottom[:, :2] * 1e3).tolist())
        (poly,) = overlap.to_polygons()  # one region
        points = []
        for i in combo.contacts:
            c = states.candidates[i]
            if c.kind == "vertex-face":
                points.append(peg[c.pair.insertor, :2] * 1e3)
                corners.add(c.pair.insertor)
            elif c.kind == "face-vertex":
                points.append(s.fw.vertices[c.pair.container, :2] * 1e3)
            else:
                a, b = (peg[v, :2] * 1e3 for v in s.fi.edges[c.pair.insertor])
                cc, d = (s.fw.vertices[v, :2] * 1e3 for v in s.fw.edges[c.pair.container])
                points.append(_crossing(a, b, cc, d))
        points = np.array(points)
        assert len(points) == len(poly)
        distance = np.linalg.norm(points[:, None] - np.asarray(poly)[None], axis=2)
        assert distance.min(axis=1).max() < 1e-6 and distance.min(axis=0).max() < 1e-6  # 1 nm
        # The state's own contact points (the schedule's, insertor frame) are those vertices too,
        # at the witness; the candidates' nominal points are not (the overlap is an error wide).
        own = P.apply(states.points_of(combo))
        assert np.abs(own[:, 2] - top).max() < 1e-9
        near = np.linalg.norm(own[:, None, :2] * 1e3 - np.asarray(poly)[None], axis=2)
        assert near.min(axis=1).max() < 1e-6 and near.min(axis=0).max() < 1e-6
        assert combo.margin > states.stats["resolution"] and combo.exact_margin > states.stats["geometric_tolerance"]
    assert len(end) >= 5 and len(corners) == 5  # every corner of the peg lands in some state
    states = contact_states(s.ins, s.wide, inside, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                            horizon=h)
    assert states.combinations and states.stats["coplanar"]["combinations"] == 0


def test_face_states_come_in_orbits_and_their_images_regions_are_the_projected_ones(monkeypatch):
    """On the square peg's entry the face states (strips and L-shaped corners of the end face on
    the top face) are searched once per orbit of the square's symmetries, the others being
    images (the plane's equality rows, all pool points' gaps, map onto themselves); the
    schedule maps an image's region from its source's without projecting (its contact data
    map: contact points merged alike on both), and the mapped region equals the image's own
    projection."""
    from pipeline import schedule
    from pipeline.config import load_config
    from pipeline.testing import assert_same_region

    config = ROOT / "configs" / "square_peg.yaml"
    s = configured_pair(config)
    h = contact_horizon(s.cfg, s.con, s.ins, s.traj)
    states = contact_states(s.ins, s.wide, s.cps[0], s.traj, s.pert, insertor_features=s.fi,
                            container_features=s.fw, horizon=h, clearance=s.cfg.contacts.clearance)
    flat = {tuple(m) for f in states.stats["coplanar"]["faces"] for m in f["states"]}
    faces = [c for c in states.combinations if c.contacts in flat]
    images = [c for c in faces if c.image is not None]
    assert len(faces) >= 8 and len(images) >= len(faces) / 3
    options = load_config(config).schedule.for_insertor(s.ins)
    projected = []
    original = schedule.combination_region

    def counting(*args, index=0, **kwargs):
        projected.append(index)
        return original(*args, index=index, **kwargs)

    monkeypatch.setattr(schedule, "combination_region", counting)
    regions = schedule.combination_regions(states, options)
    monkeypatch.undo()
    index = {c.contacts: k for k, c in enumerate(states.combinations)}
    checked = 0
    for c in images:
        k = index[c.contacts]
        assert k not in projected  # mapped
        if len(c.contacts) > 4:
            continue  # an L-shaped corner: a second of projection each; the strips suffice
        r = regions[k]
        assert_same_region(r.region, original(r.points, r.normals, r.slidings, options).region)
        checked += 1
    assert checked >= 2


def test_face_pairs_beyond_the_pool_limit_or_the_time_limit_are_reported_incomplete(tmp_path, monkeypatch):
    """A face pair whose pool exceeds the limit (a tessellated boundary: a filleted peg's end face
    over the top face has hundreds of candidates, and its subsets ran for more than ten minutes)
    is not enumerated, and a spent time limit stops the face pairs too; either way the point
    says that states may be missing, and its verdict cannot be 'predicted'."""
    import pipeline.contacts.coplanar as coplanar
    from pipeline.schedule import incompleteness, qualify_guarantee

    s = configured_pair(_pentagonal_config(tmp_path))
    h = contact_horizon(s.cfg, s.con, s.ins, s.traj)
    entry = s.cps[0]
    full = contact_states(s.ins, s.wide, entry, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                          horizon=h)
    assert full.stats["coplanar"]["complete"] and incompleteness(full.stats) is None
    pools = sorted(f["pool"] for f in full.stats["coplanar"]["faces"] if f["states"])
    assert pools and full.stats["coplanar"]["combinations"] > 0
    monkeypatch.setattr(coplanar, "COPLANAR_POOL_LIMIT", 3)
    capped = contact_states(s.ins, s.wide, entry, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                            horizon=h)
    cop = capped.stats["coplanar"]
    assert not cop["complete"] and cop["combinations"] == 0
    stopped = [f for f in cop["faces"] if not f["complete"]]
    assert stopped and all("above the limit of 3" in f["stopped"] for f in stopped)
    why = incompleteness(capped.stats)
    assert why and "face states" in why
    assert qualify_guarantee({"verdict": "predicted"}, why)["verdict"] == "partly predicted"
    # The point-contact states are those of the full run; only the face states are missing.
    flat = {tuple(m) for f in full.stats["coplanar"]["faces"] for m in f["states"]}
    assert {c.contacts for c in capped.combinations} == {c.contacts for c in full.combinations} - flat
    # A time limit (of the whole point) too short for the face pairs: none is found, and the
    # pairs with a pool are said to be stopped.
    monkeypatch.undo()
    timed = contact_states(s.ins, s.wide, entry, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                           horizon=h, time_limit=1e-9)
    cop = timed.stats["coplanar"]
    assert cop["combinations"] == 0 and not cop["complete"]
    assert all(f.get("stopped") for f in cop["faces"] if f["pool"] >= 3 and not f["complete"])
    assert "stopped early" in incompleteness(timed.stats)  # the main enumeration's limit is said first
