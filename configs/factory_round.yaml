# NVIDIA Factory round 8 mm peg (144-sided, 0.5 mm chamfers) in its 8.1 mm through hole; metres.
# The hole mesh has T-junction cracks, welded on loading (a MeshRepairWarning says so).
name: Factory round 8 mm peg
insertor: {mesh: ../meshes/third_party/isaacgymenvs_factory/factory_round_peg_8mm_loose.obj, unit: m}
container: {mesh: ../meshes/third_party/isaacgymenvs_factory/factory_round_hole_8mm_subdiv_3x.obj, unit: m}
trajectory:
  mode: poses           # the assembled pose is the identity; start with the base 5 mm above the top face (8.992 mm)
  start: {translation: [0, 0, 0.014]}
  goal: {translation: [0, 0, 0.0]}
contact_horizon: 0.0001   # metres: the 0.057 mm radial clearance plus perturbations
# The peg's rims against the hole's cylinder and faces are contacts of smooth elements
# (pipeline.contacts.revolution, on by default), so the enumeration is complete in seconds; with
# contacts: {revolution: false} its 144 facets each become features and it does not finish.
