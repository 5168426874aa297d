"""Write a pentagonal peg and a block with a pentagonal through hole (meshes/pentagonal_peg/*.stl).

Run from the repository root: ``python meshes/make_pentagonal_peg.py`` (manifold3d, from
``pipeline[cad]``, for the block's boolean). Millimetres: a regular pentagonal prism of
circumradius 6 and length 25 standing on its end at z = 0 in its own frame, a corner on +x; a
40 x 40 x 12 block (top face z = 12) with a pentagonal hole through it whose faces are 20 um
outside the peg's (circumradius 6 + 0.02 / cos 36 deg). Sharp rims: a peg that misses the
opening lands its end face flat on the top face beside it, a face-on-face state
(:mod:`pipeline.contacts.coplanar`).
"""

from pathlib import Path

import numpy as np
import trimesh


def pentagonal_pair(radius: float = 6.0, clearance: float = 0.02, length: float = 25.0, block: float = 40.0,
                    height: float = 12.0):
    """The peg and the block (trimesh meshes, millimetres) as the module docstring says."""
    peg = trimesh.creation.cylinder(radius, length, sections=5)
    peg.apply_translation([0.0, 0.0, 0.5 * length])
    hole = trimesh.creation.cylinder(radius + clearance / np.cos(np.pi / 5), height + 2.0, sections=5)
    hole.apply_translation([0.0, 0.0, 0.5 * height])
    box = trimesh.creation.box([block, block, height])
    box.apply_translation([0.0, 0.0, 0.5 * height])
    return peg, box.difference(hole)


if __name__ == "__main__":
    out = Path(__file__).resolve().parent / "pentagonal_peg"
    out.mkdir(exist_ok=True)
    peg, block = pentagonal_pair()
    peg.export(out / "pentagonal_peg.stl")
    block.export(out / "pentagonal_hole_block.stl")
    print(f"wrote {out}/pentagonal_peg.stl and {out}/pentagonal_hole_block.stl")
