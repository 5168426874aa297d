# A triangular peg (equilateral, 5 mm circumradius) in a triangular blind hole, 30 um clearance on
# every face, sharp rims: meshes/make_triangular_peg.py. Millimetres.
name: triangular peg, blind hole
insertor: {mesh: ../meshes/triangular_peg/triangular_peg.stl, unit: mm}
container: {mesh: ../meshes/triangular_peg/triangular_hole_block.stl, unit: mm}
trajectory:
  mode: auto            # along the hole's axis, ending seated on the floor
# contact_horizon: the default for parts with a clearance (twice the nearest lateral gap, said on stderr)
