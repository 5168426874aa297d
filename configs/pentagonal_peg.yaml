# A pentagonal peg (6 mm circumradius) in a pentagonal through hole, 20 um clearance on every
# face, sharp rims: meshes/make_pentagonal_peg.py. Millimetres. A peg that misses the opening
# lands its end face flat on the top face (face-on-face states, docs/contacts.md).
name: pentagonal peg, through hole
insertor: {mesh: ../meshes/pentagonal_peg/pentagonal_peg.stl, unit: mm}
container: {mesh: ../meshes/pentagonal_peg/pentagonal_hole_block.stl, unit: mm}
trajectory:
  mode: auto            # along the hole's axis
  depth: 0.008          # metres past the entry (the hole goes through: no floor to end on)
