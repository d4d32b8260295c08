# bonepipe default configuration: the built-in 46-bone adult male torso.
# Lengths in mm. See config/schema.yaml for every key.

# bone sheet (TSV: name, type, path, units); path "builtin" = the built-in torso bone
bone_sheet: config/torso.tsv
# optional subset of bone names to build (empty = all)
include: []
# scale of the built-in torso about its origin (1 = adult male, 50th percentile)
torso_scale: 1.0
# global seed: each bone's field seed derives from it and the bone's name
seed: 20261214
# empirical ranges per bone type (reference paper Tables 2-6)
targets: config/targets.yaml

cortical_thickness_mm: 0.25
voxel_size_mm: 0.1

field:
  samples_per_mm: 5      # Eq. (1) grid density (paper: 5 samples/mm)
  buffer_mm: 0.5         # margin around the inner surface's box (paper: 0.5 mm)
  n_waves: 1000
  restrict_to_bone: true # evaluate only blocks near the bone (identical values there)

thin:
  mode: proportional     # proportional | above_target (the paper's rule)
  sdf_rays: 120
  sdf_cone_deg: 120      # passed to PyMeshLab, which ignores it (src/bonepipe/thin.py)
  spacing_mm: 0.1        # grid on which the thinned surface is extracted

validate:
  sdf_rays: 30           # rays for the mesh Tb.Th / Tb.Sp shape diameter
  n_subvolumes: 2        # cubic sub-volumes per bone measured at a finer voxel size
  subvolume_mm: 2.0      # cube edge (mm)
  subvolume_voxel_mm: 0.02
  sample_mm: 4.0         # cubes about the same centres where the SDF and the label-volume
                         # metrics are measured (0 sub-volumes: the whole bone instead)

report:
  closeup_mm: 3.0        # edge of the thickness-coloured close-up cube

# per bone type; "default" fills keys a type does not set.
# volume_fraction is D of Eq. (2) before thinning; keep_fraction is s of the
# proportional rule (calibration-study.md); thickness_target_mm is T* of the
# above_target rule.
bone_types:
  default:
    volume_fraction: 0.5
    wavelength_mm: 0.65
    spectral_width: 0.15
    cone_half_angle_deg: null
    thickness_target_mm: 0.15
    keep_fraction: 0.40
  vertebra: {}
  rib: {}
  clavicle: {}
  sternum:
    wavelength_mm: 0.62
    cone_half_angle_deg: 45
    thickness_target_mm: 0.12
  scapula: {}
