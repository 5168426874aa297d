# NVIDIA Factory rectangular 8 mm peg (7.964 x 6.910 mm, bevelled vertical edges) in its
# 8.144 x 7.134 mm through hole; metres. The hole mesh has 72 open edges in 2 pieces, welded on
# loading (a MeshRepairWarning says so).
name: Factory rectangular 8 mm peg
insertor: {mesh: ../meshes/third_party/isaacgymenvs_factory/factory_rectangular_peg_8mm_loose_subdiv_3x.obj, unit: m}
container: {mesh: ../meshes/third_party/isaacgymenvs_factory/factory_rectangular_hole_8mm_subdiv_3x.obj, unit: m}
trajectory:
  mode: auto
contact_horizon: 0.0002   # metres: the 0.09 to 0.11 mm lateral clearance plus perturbations
