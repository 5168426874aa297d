"""Write a D-shaped shaft with a chamfered tip and its D-shaped blind hole (meshes/d_shaft/).

Run from the repository root: ``python meshes/make_d_shaft.py`` (needs ``pipeline[cad]``:
build123d). The same pair as ``tests/test_partial.py`` builds: surfaces of revolution that go
only partway round (docs/contacts.md, "Surfaces that go partway round").

Millimetres, one frame: the hole's axis is z, the block's top face z = 0, the hole's floor
z = -DEPTH, its flat at x = FLAT + CLEARANCE; the shaft stands on its tip at z = 0 in its own
frame, its axis z, its flat at x = FLAT.

- ``d_shaft.stl``: a 3 mm radius cylinder, 20 mm long, with a flat 2.4 mm off its axis and a
  0.3 mm 45 degree chamfer round its tip (on the cylinder and the flat);
- ``d_hole_block.stl``: a 20 x 20 x 15 mm block with the D-shaped hole 20 um larger all round,
  10 mm deep, sharp-rimmed.

Tessellated at 0.01 mm (angular 0.1 rad).
"""

from __future__ import annotations

from pathlib import Path

RADIUS = 3.0  # mm
FLAT = 2.4
LENGTH = 20.0
CHAMFER = 0.3
CLEARANCE = 0.02
DEPTH = 10.0


def main() -> None:
    from build123d import Align, Axis, Box, Cylinder, Pos, chamfer, export_stl

    out = Path(__file__).resolve().parent / "d_shaft"
    out.mkdir(exist_ok=True)
    low = (Align.CENTER, Align.CENTER, Align.MIN)
    shaft = Cylinder(RADIUS, LENGTH, align=low) - Pos(FLAT + 5, 0, LENGTH / 2) * Box(10, 10, 1.5 * LENGTH)
    shaft = chamfer(shaft.edges().group_by(Axis.Z)[0], CHAMFER)
    block = Box(20, 20, 15, align=(Align.CENTER, Align.CENTER, Align.MAX))
    hole = Pos(0, 0, -DEPTH) * (Cylinder(RADIUS + CLEARANCE, DEPTH, align=low)
                                - Pos(FLAT + CLEARANCE + 5, 0, DEPTH / 2) * Box(10, 10, 3 * DEPTH))
    export_stl(shaft, str(out / "d_shaft.stl"), tolerance=0.01, angular_tolerance=0.1)
    export_stl(block - hole, str(out / "d_hole_block.stl"), tolerance=0.01, angular_tolerance=0.1)
    print(f"wrote {out / 'd_shaft.stl'} and {out / 'd_hole_block.stl'}")


if __name__ == "__main__":
    main()
