"""Write a triangular peg and its blind hole (meshes/triangular_peg/*.stl).

Run from the repository root: ``python meshes/make_triangular_peg.py`` (manifold3d, from
``pipeline[cad]``, for the block's boolean). Millimetres: an equilateral prism of circumradius 5
and length 20 standing on its end at z = 0 in its own frame; a 30 x 30 x 15 block (top face
z = 15) with a triangular blind hole 10 mm deep whose faces are 30 um outside the peg's
(circumradius 5.06), its floor at z = 5. A three-fold symmetric pair with sharp rims, whose hole's
rim passes each of the peg's corners at the clearance: the points of the rim past a corner are
within reach of the corner's other face and behind its plane (docs/contacts.md, excluded pairs).
"""

from pathlib import Path

import trimesh

out = Path(__file__).resolve().parent / "triangular_peg"
out.mkdir(exist_ok=True)
peg = trimesh.creation.cylinder(5.0, 20.0, sections=3)
peg.apply_translation([0.0, 0.0, 10.0])
hole = trimesh.creation.cylinder(5.06, 10.01, sections=3)
hole.apply_translation([0.0, 0.0, 10.005])  # the floor at z = 5, open through the top face
block = trimesh.creation.box([30.0, 30.0, 15.0])
block.apply_translation([0.0, 0.0, 7.5])
block = block.difference(hole)
peg.export(out / "triangular_peg.stl")
block.export(out / "triangular_hole_block.stl")
print(f"wrote {out}/triangular_peg.stl and {out}/triangular_hole_block.stl")
