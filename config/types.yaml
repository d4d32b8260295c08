# One bone of each type from the built-in torso at 35 % size, default resolution
# (5 samples/mm field, 0.07 mm thinning grid, 0.1 mm labels): ./run.sh --configfile config/types.yaml
bone_sheet: config/torso.tsv   # the procedural torso (the default is the real one)
include: [T6, rib_L6, sternum, clavicle_L, scapula_L]
torso_scale: 0.35
validate:
  sdf_rays: 30
  n_subvolumes: 8         # Tb.Th and Tb.Sp of two 1 mm cubes moved 14 % from seed to seed
  subvolume_mm: 1.0       # the 35 % rib holds four
  subvolume_voxel_mm: 0.02
  sample_mm: 2.0
report:
  closeup_mm: 1.5
