# AGH scene_props square peg (28.284 mm) in its through-hole box (28.991 mm, 60 x 60 x 50).
name: AGH square peg, through hole
insertor: {mesh: ../meshes/third_party/agh_scene_props/4gon_peg.stl, unit: mm}
container: {mesh: ../meshes/third_party/agh_scene_props/4gon_box_t5mm.stl, unit: mm}
trajectory:
  mode: auto
  depth: 0.05           # metres past the opening: the leading end reaches the far side (through)
contact_horizon: 0.0005   # metres: the 0.354 mm radial clearance at the corners plus perturbations
