# A generated round peg (8 mm, 0.5 mm x 45 degree tip chamfer) in a chamfered blind hole (8.1 mm,
# 10 mm deep): exact STEP solids from meshes/make_round_peg.py, read with pipeline[cad].
# The STEP files carry their own unit (millimetres); the tessellation follows `tessellation`.
name: generated round peg, chamfered blind hole (STEP)
insertor: {mesh: ../meshes/round_peg/round_peg.step, tessellation: 2.0e-6}
container: {mesh: ../meshes/round_peg/round_hole_block.step, tessellation: 2.0e-6}
trajectory:
  mode: auto            # along the hole's axis, ending seated on the floor
contact_horizon: 0.0001   # metres: the 50 um radial clearance plus perturbations
# The rims, cylinders, cones and planes about the axis are contacts of smooth elements
# (pipeline.contacts.revolution, on by default): no time limit is needed.
