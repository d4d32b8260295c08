# Small test build: three bones of three types from the built-in torso at 35 % size
# (the whole workflow in a few minutes on two cores). Use with --configfile config/test.yaml.
bone_sheet: config/torso.tsv   # the procedural torso (the default is the real one)
include: [T1, rib_L1, clavicle_L]
torso_scale: 0.35
validate:
  sdf_rays: 30
  n_subvolumes: 2
  subvolume_mm: 1.0        # the 35 % bones hold no 2 mm cube
  subvolume_voxel_mm: 0.02
  sample_mm: 2.0
report:
  closeup_mm: 1.5
