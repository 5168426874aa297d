"""A D-shaped shaft in a D-shaped hole: surfaces of revolution that go only partway round.

The parts are made here with build123d (a 3 mm cylinder with a flat 2.4 mm off its axis and a
0.3 mm tip chamfer; the hole 20 um larger all round, 10 mm deep), so the expected coverage of
each surface is the construction's: the flat cuts an arc of ``2 acos(2.4 / 3)`` out of the
peg's cylinder.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("build123d")

from pipeline.contacts import contact_states  # noqa: E402
from pipeline.contacts.revolution import COVER_BINS, coaxial_profiles, placed, revolution_contacts  # noqa: E402
from pipeline.testing import configured_pair  # noqa: E402

R_PEG, FLAT, C = 3.0, 2.4, 0.02  # mm


@pytest.fixture(scope="module")
def d_fit(tmp_path_factory):
    from build123d import Align, Axis, Box, Cylinder, Pos, chamfer, export_stl

    folder = tmp_path_factory.mktemp("dshaft")
    peg = Cylinder(R_PEG, 20, align=(Align.CENTER, Align.CENTER, Align.MIN)) - Pos(FLAT + 5, 0, 10) * Box(10, 10, 30)
    peg = chamfer(peg.edges().group_by(Axis.Z)[0], 0.3)
    block = Box(20, 20, 15, align=(Align.CENTER, Align.CENTER, Align.MAX))
    hole = Pos(0, 0, -10) * (Cylinder(R_PEG + C, 10, align=(Align.CENTER, Align.CENTER, Align.MIN))
                             - Pos(FLAT + C + 5, 0, 5) * Box(10, 10, 30))
    export_stl(peg, str(folder / "d_peg.stl"), tolerance=0.01, angular_tolerance=0.1)
    export_stl(block - hole, str(folder / "d_block.stl"), tolerance=0.01, angular_tolerance=0.1)
    path = folder / "d.yaml"
    path.write_text(f"insertor: {{mesh: {(folder / 'd_peg.stl').as_posix()}, unit: mm}}\n"
                    f"container: {{mesh: {(folder / 'd_block.stl').as_posix()}, unit: mm}}\n"
                    "trajectory: {mode: auto}\ncontacts: {time_limit: 60}\n")
    from pipeline.config import build_trajectory

    s = configured_pair(str(path))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        build_trajectory(s.cfg, s.ins, s.con)  # what it says
    return s, [str(w.message) for w in caught]


def test_a_d_shaped_fit_goes_in_along_its_cylinders_common_axis(d_fit):
    """The hole section's centroid and the peg's lie off their cylinders' axes by amounts that
    differ with the clearance (and the peg's principal axis is micro-radians off its cylinder's):
    the automatic trajectory is moved onto the common axis, so that the rims and cylinders are
    contacts of smooth elements (before, they were 0.2 um apart and every facet was a contact)."""
    s, said = d_fit
    prof = coaxial_profiles(s.ins, s.wide, s.traj)
    assert prof is not None
    for x in (0.0, 0.5, 1.0):
        assert placed(prof[0], prof[1], s.traj.pose(x), 0.0) is not None
    assert any("cylinder axis on the container's" in m for m in said)


def test_the_d_shafts_surfaces_and_rims_stop_at_its_flat(d_fit):
    s, _ = d_fit
    pi, pc = coaxial_profiles(s.ins, s.wide, s.traj)
    assert pi.partial and pc.partial
    for prof, r, flat in ((pi, R_PEG, FLAT), (pc, R_PEG + C, FLAT + C)):
        cyl = prof.kinds.index("cylinder")
        expected = 1 - np.arccos(flat / r) / np.pi
        assert prof.segment_cover[cyl].mean() == pytest.approx(expected, abs=2.0 / COVER_BINS)
        # Its circles: partial like the cylinder (the peg's tip and top rims, the hole's top rim).
        on = [c for c in range(len(prof.circles)) if cyl in prof.circle_segments[c]]
        assert on and all(prof.circle_cover[c].mean() <= expected + 2.0 / COVER_BINS for c in on)
    # The block's top face goes all round the hole; the peg's end face reaches its chamfer (the
    # circle at 2.7 mm) only beside the flat.
    top = [j for j in range(len(pc.kinds)) if pc.kinds[j] == "plane" and pc.segments[j][0, 1] > 0]
    assert top and pc.segment_cover[top[0]].all()
    tip = np.flatnonzero(np.isclose(pi.circles[:, 0], 2.7e-3, atol=1e-6))
    assert len(tip) == 1 and not pi.circle_cover[tip[0]].all()


def test_no_sampled_contact_of_the_d_shaft_lies_where_its_surfaces_stop(d_fit):
    """Every sampled rim point is a point of its part's mesh (within the tessellation's deviation),
    never one of the full circle's beyond the flat (which would be 0.6 mm off the part)."""
    import trimesh

    from pipeline.contacts.linearisation import box_reach
    from pipeline.contacts.resolution import default_geometric_tolerance

    s, _ = d_fit
    pi, pc = coaxial_profiles(s.ins, s.wide, s.traj)
    geo = default_geometric_tolerance(s.wide)
    meshes = {"insertor": s.ins.trimesh(), "container": s.wide.trimesh()}
    tol = max(pi.deviation, pc.deviation) + 1e-6
    seen = 0
    for cp in s.cps:
        got = revolution_contacts(pi, pc, cp, s.traj, s.pert, horizon=max(q.gap for q in cp.pairs),
                                  reach=box_reach(s.ins, cp.pose, s.pert), geometric=geo)
        assert got is not None
        for c in got[0] + got[1]:
            if c.kind == "circle-surface":  # the insertor's rim point, its frame
                where, x = "insertor", c.point_insertor
            else:  # the container's rim point, its frame
                where, x = "container", c.point
            _, d, _ = trimesh.proximity.closest_point(meshes[where], x[None])
            assert d[0] <= tol, (where, x)
            seen += 1
    assert seen > 50


def test_the_d_shafts_contact_states_are_complete_and_checked(d_fit):
    """At the entry (the peg's chamfer onto the hole's rim): the states are complete within the
    time limit and every one is checked as a finite pose, those mixing rim samples with the
    flat's facet contacts included (before: the facets of every rim were contacts, the
    enumeration stopped at its time limit with no state at all)."""
    from pipeline.realisation import ContactSpec, realise_witness

    s, _ = d_fit
    cp = s.cps[0]
    st = contact_states(s.ins, s.wide, cp, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                        time_limit=60, clearance=s.cfg.contacts.clearance)
    assert st.stats["complete"] and st.stats["mixed_unchecked"] == 0
    assert len(st.combinations) > 0
    assert any(st.candidates[i].geometry is not None for c in st.combinations for i in c.contacts)
    size = float(np.ptp(s.ins.vertices, axis=0).max())
    for combo in st.combinations:
        assert combo.exact_margin is not None  # checked as a finite pose
        specs = [ContactSpec(c.kind, c.pair.insertor, c.pair.container, tuple(c.normal.tolist()), c.geometry)
                 for c in (st.candidates[i] for i in combo.contacts)]
        _, residual = realise_witness(cp.pose, combo.witness, specs, s.fi, s.fw, length=size)
        assert residual <= st.stats["geometric_tolerance"]
