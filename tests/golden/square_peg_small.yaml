# The paper's figure-4 square peg in its zero-clearance blind hole (meshes/make_square_peg.py).
# Model units taken as millimetres: a 2 x 2 mm peg, frame origin 4 mm above its base.
name: square peg-in-hole (paper figure 4)
insertor: {mesh: ../../meshes/square_peg/square_peg.stl, unit: mm}
container: {mesh: ../../meshes/square_peg/square_hole_block.stl, unit: mm}
trajectory:
  mode: auto            # from the parts' symmetry: along the hole's axis, ending seated on the floor
contacts:
  clearance: 1.0e-7
  translation: 1.0e-5
  rotation: 0.002
