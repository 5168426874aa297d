# The generated round peg (8 mm) in its blind hole (8.1 mm, 10 mm deep) without chamfers: sharp
# rims, 72 sides (meshes/make_round_peg.py). A lateral error above the 50 um clearance lands the
# peg's end face on the block's top face: face states, blocked short of the goal
# (pipeline.contacts.faces; docs/contacts.md, "Sharp rims").
name: generated round peg, sharp rims, blind hole
insertor: {mesh: ../meshes/round_peg/round_peg_sharp_72.stl, unit: mm}
container: {mesh: ../meshes/round_peg/round_hole_block_sharp_72.stl, unit: mm}
trajectory:
  mode: auto            # along the hole's axis, ending seated on the floor
contact_horizon: 0.0001   # metres: the 50 um radial clearance plus perturbations
