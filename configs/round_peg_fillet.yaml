# The generated round peg with a 0.5 mm fillet on its tip (a torus tangent to the cylinder and to
# the tip's face) in the chamfered blind hole of round_peg.yaml: exact STEP solids from
# meshes/make_round_peg.py, read with pipeline[cad]. The fillet is read from the B-rep as the
# chords of its meridian arc (pipeline.contacts.revolution, ARC_SAGITTA), one smooth element.
name: generated round peg with a filleted tip, chamfered blind hole (STEP)
insertor: {mesh: ../meshes/round_peg/round_peg_fillet.step, tessellation: 2.0e-6}
container: {mesh: ../meshes/round_peg/round_hole_block.step, tessellation: 2.0e-6}
trajectory:
  mode: auto            # along the hole's axis, ending seated on the floor
contact_horizon: 0.0001   # metres: the 50 um radial clearance plus perturbations
