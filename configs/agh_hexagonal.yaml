# AGH scene_props hexagonal peg in its hexagonal through hole.
name: AGH hexagonal peg, through hole
insertor: {mesh: ../meshes/third_party/agh_scene_props/6gon_peg.stl, unit: mm}
container: {mesh: ../meshes/third_party/agh_scene_props/6gon_box_t5mm.stl, unit: mm}
trajectory:
  mode: auto
  depth: 0.05
contact_horizon: 0.0006   # metres: the 0.433 mm corner clearance plus perturbations
