# Full-size validation build (issue 15): ten bones of all five types, every metric sampled in
# eight 3 mm cubes at 0.02 mm and the voxel Conn.D in 24 (cube-to-cube standard errors reported),
# plus one 1 mm cube per type (in its first bone: validate.check_bones) measured again at 0.01 mm.
# ./run.sh --configfile config/validation.yaml --config mem_budget_mb=40000
bone_sheet: config/torso.tsv   # the procedural torso (the default is the real one)
include: [T6, T12, L3, rib_L2, rib_R6, rib_L10, sternum, clavicle_L, clavicle_R, scapula_L]
validate:
  n_subvolumes: 8
  subvolume_mm: 3.0
  subvolume_voxel_mm: 0.02
  sample_mm: 3.0
  n_connectivity_cubes: 24   # the voxel Conn.D's standard error under 5 % (8 cubes: 8.6 % on T6)
  check_voxel_mm: 0.01
  check_cube_mm: 1.0
