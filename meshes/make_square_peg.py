"""Write the paper's figure-4 square peg and blind hole (meshes/square_peg/*.stl).

Run from the repository root: ``python meshes/make_square_peg.py``. Units: the paper's model units,
declared as millimetres in configs/square_peg.yaml. Zero clearance, as in the paper.
"""

from pathlib import Path

import trimesh

from pipeline.paper import square_peg_meshes

out = Path(__file__).resolve().parent / "square_peg"
out.mkdir(exist_ok=True)
(peg_v, peg_f), (blk_v, blk_f) = square_peg_meshes()
trimesh.Trimesh(peg_v, peg_f, process=False).export(out / "square_peg.stl")
trimesh.Trimesh(blk_v, blk_f, process=False).export(out / "square_hole_block.stl")
print(f"wrote {out}/square_peg.stl and {out}/square_hole_block.stl")
