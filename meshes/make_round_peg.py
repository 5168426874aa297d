"""Write a round peg with a chamfered tip and its chamfered blind hole (meshes/round_peg/).

Run from the repository root: ``python meshes/make_round_peg.py [--sides 36 72 144 288]``
(needs ``pipeline[cad]``: build123d for the STEP files, manifold3d for the meshes' boolean).

Millimetres, one frame: the hole's axis is z, the block's top face z = 0, the hole's floor
z = -DEPTH; the peg stands on its tip at z = 0 in its own frame, its axis z.

- ``round_peg.step``, ``round_hole_block.step``: exact B-reps (cylinders, 45 degree cones, planes);
- ``round_peg_<N>.stl``, ``round_hole_block_<N>.stl``: the same solids tessellated with N sides
  around (vertices on the exact circles), for the tessellation-independence checks;
- ``round_peg_fillet.step``: the peg with a 0.5 mm fillet (a torus, tangent to the cylinder and
  to the tip's face) in place of the chamfer, for the same hole;
- ``round_peg_sharp_72.stl``, ``round_hole_block_sharp_72.stl``: both without chamfers (sharp
  rims), 72 sides.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

PEG_RADIUS = 4.0  # mm
PEG_LENGTH = 20.0
HOLE_RADIUS = 4.05  # 50 um radial clearance
DEPTH = 10.0
CHAMFER = 0.5  # 45 degrees, on the peg's tip and on the hole's rim
FILLET = 0.5  # the filleted peg's tip
BLOCK = (20.0, 20.0, 15.0)


def step_parts(folder: Path) -> None:
    """The exact solids, as STEP."""
    from build123d import Align, Axis, Box, Cylinder, Pos, chamfer, export_step, fillet

    peg = Cylinder(PEG_RADIUS, PEG_LENGTH, align=(Align.CENTER, Align.CENTER, Align.MIN))
    peg = chamfer(peg.edges().group_by(Axis.Z)[0], CHAMFER)
    block = Box(*BLOCK, align=(Align.CENTER, Align.CENTER, Align.MAX))
    hole = Pos(0, 0, -DEPTH) * Cylinder(HOLE_RADIUS, DEPTH, align=(Align.CENTER, Align.CENTER, Align.MIN))
    block = block - hole
    rim = block.edges().filter_by(lambda e: abs(e.center().Z) < 1e-9 and e.radius > 1.0 if e.geom_type.name == "CIRCLE"
                                  else False)
    block = chamfer(rim, CHAMFER)
    export_step(peg, str(folder / "round_peg.step"))
    rounded = Cylinder(PEG_RADIUS, PEG_LENGTH, align=(Align.CENTER, Align.CENTER, Align.MIN))
    export_step(fillet(rounded.edges().group_by(Axis.Z)[0], FILLET), str(folder / "round_peg_fillet.step"))
    export_step(block, str(folder / "round_hole_block.step"))


def _revolve(profile, sides: int):
    """The solid of revolution of a closed (r, z) profile about z, with ``sides`` facets around."""
    import trimesh

    return trimesh.creation.revolve(np.asarray(profile, dtype=float), sections=sides)


def mesh_parts(folder: Path, sides: int) -> None:
    """The solids with ``sides`` facets around (the profiles revolved; the block by a boolean)."""
    import trimesh

    c = CHAMFER
    peg = _revolve([[0, 0], [PEG_RADIUS - c, 0], [PEG_RADIUS, c], [PEG_RADIUS, PEG_LENGTH], [0, PEG_LENGTH]], sides)
    # The cavity: the hole with its rim chamfer, extended above the top face to cut cleanly.
    R = HOLE_RADIUS
    cavity = _revolve([[0, -DEPTH], [R, -DEPTH], [R, -c], [R + c, 0], [R + c + 1.0, 1.0], [0, 1.0]], sides)
    box = trimesh.creation.box(extents=BLOCK)
    box.apply_translation([0, 0, -BLOCK[2] / 2])
    block = box.difference(cavity, engine="manifold")
    peg.export(folder / f"round_peg_{sides}.stl")
    block.export(folder / f"round_hole_block_{sides}.stl")


def sharp_parts(folder: Path, sides: int = 72) -> None:
    """The same peg and hole without chamfers (sharp rims, 50 um radial clearance), ``sides``
    facets around: ``round_peg_sharp_<N>.stl``, ``round_hole_block_sharp_<N>.stl``."""
    import trimesh

    peg = _revolve([[0, 0], [PEG_RADIUS, 0], [PEG_RADIUS, PEG_LENGTH], [0, PEG_LENGTH]], sides)
    cavity = _revolve([[0, -DEPTH], [HOLE_RADIUS, -DEPTH], [HOLE_RADIUS, 1.0], [0, 1.0]], sides)
    box = trimesh.creation.box(extents=BLOCK)
    box.apply_translation([0, 0, -BLOCK[2] / 2])
    block = box.difference(cavity, engine="manifold")
    peg.export(folder / f"round_peg_sharp_{sides}.stl")
    block.export(folder / f"round_hole_block_sharp_{sides}.stl")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sides", type=int, nargs="*", default=[36, 72, 144, 288])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent / "round_peg"))
    args = parser.parse_args(argv)
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    step_parts(folder)
    for n in args.sides:
        mesh_parts(folder, n)
    sharp_parts(folder)
    print(f"wrote {folder}: round_peg.step, round_hole_block.step, meshes with {args.sides} sides and the sharp "
          f"pair with 72")


if __name__ == "__main__":
    main()
