# A D-shaped shaft (3 mm radius, a flat 2.4 mm off its axis, a 0.3 mm tip chamfer) in a
# sharp-rimmed D-shaped blind hole 20 um larger all round, 10 mm deep (meshes/make_d_shaft.py).
# Its cylinders go only partway round: the rims and cylinders are contacts of smooth elements
# where they exist, the flat's features facets (docs/contacts.md, "Surfaces that go partway
# round"). The automatic trajectory puts the two cylinders on one axis.
name: D-shaped shaft in a D-shaped blind hole
insertor: {mesh: ../meshes/d_shaft/d_shaft.stl, unit: mm}
container: {mesh: ../meshes/d_shaft/d_hole_block.stl, unit: mm}
trajectory:
  mode: auto            # along the hole's axis, ending seated on the floor
# contact_horizon: the default (twice the nearest lateral approach, 38 um); the bounds follow it.
