# The paper's figure-4 square peg in its zero-clearance blind hole (meshes/make_square_peg.py).
# Model units taken as millimetres: a 2 x 2 mm peg, frame origin 4 mm above its base.
name: square peg-in-hole (paper figure 4)
insertor: {mesh: square_peg/square_peg.stl, unit: mm}
container: {mesh: square_peg/square_hole_block.stl, unit: mm}
trajectory:
  mode: auto            # from the parts' symmetry: along the hole's axis, ending seated on the floor
contacts:
  clearance: 1.0e-6     # metres: the paper's "differential" clearance, small against the perturbation
  translation: 1.0e-4   # metres, each component of dp
  rotation: 0.02        # radians, each component of dw
