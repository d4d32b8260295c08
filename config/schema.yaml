$schema: "https://json-schema.org/draft/2020-12/schema"
description: >-
  bonepipe configuration. Every default lives here (bonepipe.config applies them under a user's
  config, deep-merged); lengths in mm.
type: object
additionalProperties: false
properties:
  bone_sheet:
    type: string
    description: >-
      TSV of the bones to build, columns name, type, path, units and optionally bv_tv_target_pct
      (config/bone_sheet.schema.yaml); path `builtin` takes the bone from the built-in procedural torso,
      `builtin:NAME` the built-in bone NAME.
  density_scan:
    type: boolean
    default: false
    description: >-
      Also write results/density_scan/ (the bones side by side with their BV/TV targets, table and
      figure); config/density_scan.yaml sets it with its sheet of one vertebra at four densities.
  include:
    type: array
    items: {type: string}
    default: []
    description: Names of the bones to build from the sheet (empty = all).
  torso_scale:
    oneOf:
      - type: number
        exclusiveMinimum: 0
      - type: array
        items: {type: number, exclusiveMinimum: 0}
        minItems: 3
        maxItems: 3
    default: 1.0
    description: >-
      Scale of the built-in procedural torso (its `builtin` bones only) about its origin (1 = adult male, 50th percentile): one number, or
      three for the torso frame's x (left-right), y (anterior-posterior) and z (height) apart, so
      girth and height vary independently (min^2/max of the three at least 0.2).
  cohort:
    type: object
    default: {}
    propertyNames: {pattern: "^[A-Za-z][A-Za-z0-9_]*$"}
    additionalProperties: {type: object}
    description: >-
      Several phantoms in one run: NAME -> the config keys this phantom sets over the rest of the
      config (e.g. `torso_scale`, `bone_sheet`, `include`, `seed`), each built under its own tree
      cohort/NAME/ (results/, logs/, benchmarks/, resources/); empty: one phantom in the working
      directory.
  tree:
    type: string
    default: ""
    description: >-
      Directory the phantom's files go under, relative to the working directory (set by `cohort` for
      each of its phantoms; leave it empty).
  mem_budget_mb:
    type: [integer, "null"]
    exclusiveMinimum: 0
    default: null
    description: >-
      The most memory one job may ask for (MB). A bone whose largest job estimate is over it is
      refused at its field stage, before any large allocation, with the estimate and what to change
      (the other bones carry on). Empty: snakemake's `--resources mem_mb` where given, else this
      machine's memory; set it on a cluster (its largest node's memory) to have the check there.
  borrow_idle_cores:
    type: boolean
    default: true
    description: >-
      thin and tune (the shape diameter and the extraction) also use the cores of their machine that
      no other process is using, checked every half second: the last bones of a run, a bone built
      alone and a large job that the memory budget runs by itself use both cores. The rules still
      ask for one core, so two jobs never oversubscribe two; a job uses at most the run's --cores,
      and a cluster job confined to its cores borrows nothing. The results do not depend on it.
  seed:
    type: integer
    minimum: 0
    default: 20261214
    description: Global seed; each bone's field seed derives from it and the bone's name.
  targets:
    type: string
    default: config/targets.yaml
    description: YAML of the empirical morphometry ranges per bone type (reference paper, Tables 2-6).
  targets_overrides:
    type: array
    items: {type: string}
    default: []
    description: >-
      YAML files of ranges that replace those of `targets`, metric by metric per bone type, in
      order (a preset's own ranges: config/presets/).
  cortical_thickness_mm:
    type: number
    exclusiveMinimum: 0
    default: 0.25
    description: Cortical shell thickness; the inner cortical surface is the outer one offset inward by it.
  voxel_size_mm:
    type: number
    exclusiveMinimum: 0
    default: 0.1
    description: Voxel edge of the label volumes (labels.nii.gz).
  field:
    type: object
    additionalProperties: false
    default: {}
    description: The Gaussian random field of Eq. (1).
    properties:
      samples_per_mm:
        type: number
        exclusiveMinimum: 0
        default: 5
        description: Grid density of the field (the reference paper's 5 samples/mm).
      buffer_mm:
        type: number
        minimum: 0
        default: 0.5
        description: Margin of the field's grid around the inner surface's bounding box.
      n_waves:
        type: integer
        minimum: 1
        default: 1000
        description: Number of cosine waves N in Eq. (1).
      restrict_to_bone:
        type: boolean
        default: true
        description: Evaluate the field only in blocks near the bone (the values there are identical).
  clip:
    type: object
    additionalProperties: false
    default: {}
    description: The Boolean intersection of the iso-surface with the bone.
    properties:
      band_min_faces:
        type: integer
        minimum: 0
        default: 12000000
        description: >-
          From this many iso-surface faces on, the Boolean runs in a band about the bone surface
          (less memory); below, on the whole surfaces (docs/design.md says why clip's is high).
  thin:
    type: object
    additionalProperties: false
    default: {}
    description: Shape-diameter-function thinning.
    properties:
      mode:
        type: string
        enum: [proportional, above_target]
        default: proportional
        description: >-
          `proportional`: every vertex moves inward by (1 - s) T / 2 (s = keep_fraction);
          `above_target` (the reference paper's rule): by (T - T*) / 2 where T exceeds T*.
      sdf_rays:
        type: integer
        minimum: 1
        default: 20
        description: >-
          Rays per face of the shape diameter function (Shapira et al. 2008 use about 30); 20 from
          every face is nearer 30 from every face than 30 from sampled faces, and cheaper.
      sdf_cone_deg:
        type: number
        exclusiveMinimum: 0
        exclusiveMaximum: 180
        default: 120
        description: Full opening angle of the shape diameter function's cone of rays about the inward normal.
      sdf_sample_mm:
        type: number
        minimum: 0
        default: 0
        description: >-
          The shape diameter is cast from one face per cube of this edge and spread to the others
          (0 = every face); 0.1 mm keeps the mean thickness within 1 %, but the spreading costs
          about what it saves.
      spacing_mm:
        type: number
        exclusiveMinimum: 0
        default: 0.07
        description: >-
          Grid on which the thinned surface is extracted (necks thinner than it close: at 0.1 mm a
          cube's Conn.D read half its 0.05 mm value; 0.07 mm has twice 0.1 mm's faces).
      max_passes:
        type: integer
        minimum: 1
        default: 1
        description: >-
          Most thinning passes; each measures the SDF afresh, and the passes after the first aim
          the mean SDF at the type's thickness_target_mm (1 = the rule once; a pass that would
          leave the largest piece under 99 % of the volume is undone).
      tolerance:
        type: number
        minimum: 0
        default: 0.05
        description: >-
          The passes stop once the mean SDF is within this fraction of the target (the mean move a
          pass would ask for is below tolerance x target / 2).
  tune:
    type: object
    additionalProperties: false
    default: {}
    description: Connectivity tuning (between thin and assemble) toward the type's conn_d_target_mm3.
    properties:
      tolerance:
        type: number
        exclusiveMinimum: 0
        exclusiveMaximum: 1
        default: 0.05
        description: Tuning stops once Conn.D is within this fraction above the target.
      max_rounds:
        type: integer
        minimum: 1
        default: 8
        description: Most rounds of cuts (each half the pro-rata count still above the target).
      cut_radius_ratio:
        type: number
        exclusiveMinimum: 0.5
        default: 0.8
        description: >-
          Radius of the ball that cuts a neck, in units of the neck's shape diameter (the neck must
          be a single tube within a ball 1/1.1 of it).
      margin_mm:
        type: number
        minimum: 0
        default: 0.5
        description: >-
          Depth inside the bone from which Conn.D is measured (the struts cut at the cortex carry
          no handle there); validate's Conn.D uses the same.
  assemble:
    type: object
    additionalProperties: false
    default: {}
    description: The union with the cortical shell (Eq. 3) and the marrow.
    properties:
      band_min_faces:
        type: integer
        minimum: 0
        default: 3000000
        description: From this many thinned-surface faces on, the Booleans run in a band about the inner surface.
  validate:
    type: object
    additionalProperties: false
    default: {}
    description: Morphometry of each bone.
    properties:
      sdf_rays:
        type: integer
        minimum: 0
        default: 30
        description: Rays of the shape diameter for Tb.Th.SDF and Tb.Sp.SDF (0 = not measured).
      sdf_sample_mm:
        type: number
        minimum: 0
        default: 0.05
        description: >-
          Those rays cast from one face per cube of this edge, the other faces taking the nearest
          cast face's value (0 = every face casts; 0.05 mm moved T6's means by 0.3 % and less, and
          saves about a third of their time).
      n_subvolumes:
        type: integer
        minimum: 0
        default: 2
        description: >-
          Cubes per bone, drawn from the seed inside the inner surface, where the SDF and the voxel
          metrics are measured (0 = the label metrics over the whole bone).
      subvolume_mm:
        type: number
        exclusiveMinimum: 0
        default: 2.0
        description: Edge of the cubes voxelized from the mesh at subvolume_voxel_mm.
      subvolume_voxel_mm:
        type: number
        exclusiveMinimum: 0
        default: 0.02
        description: Voxel size of those cubes.
      n_connectivity_cubes:
        type: integer
        minimum: 0
        default: 0
        description: >-
          Cubes (of subvolume_mm at subvolume_voxel_mm) whose voxel Conn.D is averaged, the
          n_subvolumes cubes first and further cubes of the same draw after them, voxelized for the
          Conn.D alone (about 2 s a 3 mm cube); at most n_subvolumes = those alone. The Conn.D varies
          from cube to cube more than the other metrics: 8 cubes of 3 mm left a standard error of
          8.6 % on T6, 24 cubes 4.0 %.
      sample_mm:
        type: number
        exclusiveMinimum: 0
        default: 4.0
        description: Edge of the cubes about the same centres where the SDF and the label-volume metrics are measured.
      n_fabric_cubes:
        type: integer
        minimum: 0
        default: 12
        description: >-
          Cubes per bone, drawn from the seed inside the inner surface, where the fabric (mean
          intercept length, BoneJ's DA) and its angle to the bone's principal axis are measured
          (the longest intercept's axis, or for a type with a cone of waves, whose plates lie
          across the principal axis, the shortest's: their normal) (0 = none).
      fabric_cube_mm:
        type: number
        exclusiveMinimum: 0
        default: 1.5
        description: Edge of those cubes (small enough to fit a rib's cross-section).
      fabric_voxel_mm:
        type: number
        exclusiveMinimum: 0
        default: 0.03
        description: Voxel size of those cubes.
      check_voxel_mm:
        type: number
        minimum: 0
        default: 0
        description: >-
          If > 0, the first cube's centre is measured again in a cube of check_cube_mm at
          subvolume_voxel_mm and at this voxel size, and the differences reported (0 = no check).
      check_bones:
        type: string
        enum: [first_of_type, all]
        default: first_of_type
        description: >-
          Bones that carry the resolution check: the first bone of each type in the bone sheet
          (one 0.01 mm cube per type: about 20-30 s of each full-size bone's validate spared), or all.
      check_cube_mm:
        type: number
        exclusiveMinimum: 0
        default: 1.0
        description: Edge of the resolution check's cube.
  calibrate:
    type: object
    additionalProperties: false
    default: {}
    description: >-
      The calibrate rule (on demand): a grid of structures built on a cube of bone at a reference
      wavelength; per type, the wavelength nearest the centre of its ranges follows from the scaling.
    properties:
      reference_wavelength_mm:
        type: number
        exclusiveMinimum: 0
        default: 0.65
        description: Wavelength at which every candidate is built.
      keep_fractions:
        type: array
        items: {type: number, exclusiveMinimum: 0, maximum: 1}
        default: [0.3, 0.35, 0.4]
        description: Keep fractions s of the proportional rule tried.
      volume_fractions:
        type: array
        items: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
        default: [0.6, 0.7]
        description: Volume fractions D0 tried.
      cone_half_angles_deg:
        type: array
        items: {type: ["number", "null"]}
        default: [null, 30, 45]
        description: Cones of wave directions tried (null = isotropic; 30 degrees gives plates).
      girdle_half_angles_deg:
        type: array
        items: {type: ["number", "null"]}
        default: [null]
        description: >-
          Girdles of wave directions tried (null = none; struts along the principal axis), each
          with every cone that is null.
      types:
        type: array
        items: {type: string, enum: [vertebra, rib, sternum, clavicle, scapula]}
        default: []
        description: Bone types calibrated (empty = all).
      spectral_widths:
        type: array
        items: {type: number, minimum: 0}
        default: [0.05, 0.15]
        description: >-
          Spectral widths tried (a narrower spectrum allows shorter waves on the same field grid:
          the shortest is 2 h (1 + 3 w)).
      bone_mm:
        type: number
        exclusiveMinimum: 0
        default: 6.0
        description: Edge of the cube of bone each candidate is built on.
      measure_mm:
        type: number
        exclusiveMinimum: 0
        default: 2.5
        description: Edge of the central cube where Tb.Th, Tb.Sp, BV/TV and BS/TV are measured.
      voxel_mm:
        type: number
        exclusiveMinimum: 0
        default: 0.02
        description: Voxel size of that cube.
      refinements:
        type: integer
        minimum: 1
        default: 2
        description: Builds per type at the chosen wavelength (each corrects it by the measured length ratio).
      refined_candidates:
        type: integer
        minimum: 1
        default: 5
        description: >-
          Candidates nearest the centre by the scaling built and refined per type; the build nearest
          as measured is kept (near the field grid's limit the scaling misses BS/BV by up to 10 %).
  ct:
    type: object
    additionalProperties: false
    default: {}
    description: >-
      The imaging pilot (target `ct`, not part of the default build): each bone of `bones` in a body
      section, scanned by each system with XCIST and reconstructed as each of `recons` asks.
    properties:
      bones:
        type: array
        items: {type: string}
        default: [T9]
        description: Bones to image (names in the bone sheet).
      slab_mm:
        type: number
        exclusiveMinimum: 0
        default: 4.0
        description: >-
          Thickness of the phantom along z (mm), centred on the deepest point of the bone's marrow
          space; at least the beam's width across the body (ctsim checks).
      voxel_size_mm:
        type: number
        exclusiveMinimum: 0
        default: 0.1
        description: Voxel edge of the bone's grid in the phantom (mm).
      supersample:
        type: integer
        minimum: 1
        default: 4
        description: Sub-samples per voxel edge of the partial-volume fractions.
      body_diameter_mm:
        type: number
        exclusiveMinimum: 0
        default: 160.0
        description: Diameter of the soft-tissue cylinder about the bone (mm).
      body_voxel_mm:
        type: number
        exclusiveMinimum: 0
        default: 0.5
        description: Voxel edge of the body's grid (a whole multiple of voxel_size_mm).
      scan_fov_factor:
        type: number
        exclusiveMinimum: 1
        default: 1.5
        description: Detector coverage at the isocentre as a multiple of the body diameter (air beside the body keeps water at 0 HU).
      protocol:
        type: object
        additionalProperties: false
        default: {}
        description: The scan, the same for every system (so the same dose).
        properties:
          kvp: {type: number, enum: [70, 80, 90, 100, 110, 120, 130, 140], default: 120, description: Tube voltage (kV; XCIST's tungsten spectra).}
          mA: {type: number, exclusiveMinimum: 0, default: 300.0, description: Tube current (mA).}
          rotation_s: {type: number, exclusiveMinimum: 0, default: 0.5, description: Rotation time (s).}
          views: {type: integer, minimum: 16, default: 600, description: Views per rotation (one axial rotation).}
          collimation_mm: {type: number, exclusiveMinimum: 0, default: 3.0, description: Beam width along z at the isocentre (mm).}
          focal_spot_mm: {type: number, exclusiveMinimum: 0, default: 0.5, description: Focal spot width and length (mm; Gaussian).}
          effective_kev: {type: number, exclusiveMinimum: 0, default: 70.0, description: "The energy whose water mu is 0 HU after XCIST's water beam-hardening correction (keV)."}
      threshold_hu:
        anyOf: [{type: number}, {enum: [otsu, midpoint]}]
        default: otsu
        description: >-
          Bone threshold of the image morphometry (HU); otsu = each image's Otsu threshold in the region
          (adaptive); midpoint = midway between red marrow's and cortical bone's HU in XCIST's table at
          effective_kev (786 HU at 70 keV: trabeculae finer than the resolution never reach it).
      analysis_voxel_mm:
        type: number
        exclusiveMinimum: 0
        default: 0.05
        description: Isotropic grid on which the truth and each image (interpolated) are measured alike (mm).
      roi_mm:
        type: number
        exclusiveMinimum: 0
        default: 8.0
        description: In-plane edge of the measured region, about the deepest point of the marrow space (mm).
      roi_margin_mm:
        type: number
        minimum: 0
        default: 0.5
        description: Least distance of the measured region from the inner cortical surface (mm).
      systems:
        type: object
        additionalProperties: false
        default: {}
        description: >-
          The CT systems: detector (EID energy-integrating, PCD photon-counting), pixel and row size at the
          isocentre (mm), and a PCD's energy thresholds (keV; the image counts all photons above the lowest).
        properties:
          EID: &ct_system
            type: object
            additionalProperties: false
            default: {detector: EID, pixel_mm: 0.6}
            description: Energy-integrating CT, 0.6 mm class.
            properties:
              detector: {type: string, enum: [EID, PCD], description: Detector model.}
              pixel_mm: {type: number, exclusiveMinimum: 0, description: Detector pixel and row at the isocentre (mm).}
              thresholds_kev: {type: array, items: {type: number}, description: "A PCD's lower energy thresholds (keV)."}
          PCD_UHR:
            <<: *ct_system
            default: {detector: PCD, pixel_mm: 0.2, thresholds_kev: [20, 65]}
            description: Photon-counting CT, ultra-high resolution (0.2 mm).
          PCD_HR:
            <<: *ct_system
            default: {detector: PCD, pixel_mm: 0.4, thresholds_kev: [20, 65]}
            description: Photon-counting CT, high resolution (0.4 mm).
      recons:
        type: object
        additionalProperties: false
        default: {}
        description: Reconstructions of every scan.
        properties:
          bone: &ct_recon
            type: object
            additionalProperties: false
            default: {kernel: bone, fov_mm: 80.0, image_size: 1024, slice_mm: 0, slab_mm: 2.0}
            description: Sharp bone kernel, thin slices.
            properties:
              kernel: {type: string, enum: [bone, standard, soft, R-L, S-L], description: "XCIST's reconstruction kernel."}
              fov_mm: {type: number, exclusiveMinimum: 0, description: Field of view about the bone (mm).}
              image_size: {type: integer, minimum: 16, description: Pixels across the field of view.}
              slice_mm: {type: number, minimum: 0, description: "Slice thickness (mm; 0 = the system's pixel, its thinnest slice)."}
              slab_mm: {type: number, exclusiveMinimum: 0, description: "The slices cover this much about the isocentre (mm; within the beam: its edge slices lack data)."}
          chest:
            <<: *ct_recon
            default: {kernel: soft, fov_mm: 200.0, image_size: 512, slice_mm: 1.0, slab_mm: 2.0}
            description: Smooth chest kernel, 1 mm slices.
  report:
    type: object
    additionalProperties: false
    default: {}
    description: Figures of the report.
    properties:
      closeup_mm:
        type: number
        exclusiveMinimum: 0
        default: 3.0
        description: Edge of the thickness-coloured close-up cube.
      preview_faces:
        type: integer
        minimum: 1000
        default: 200000
        description: About how many faces each bone's display copy (trabecular_preview.ply) keeps; the torso figure draws these.
  bone_types:
    type: object
    additionalProperties: false
    default: {}
    description: >-
      Structure per bone type; `default` fills the keys a type does not set. A type given in a
      user's config is merged over its built-in settings.
    properties:
      default:
        type: object
        additionalProperties: false
        default: {}
        description: Settings of every type unless the type sets its own.
        properties:
          volume_fraction:
            type: number
            exclusiveMinimum: 0
            exclusiveMaximum: 1
            default: 0.5
            description: Volume fraction D of Eq. (2), before thinning.
          wavelength_mm:
            type: number
            exclusiveMinimum: 0
            default: 0.65
            description: Wavelength of the waves of Eq. (1).
          spectral_width:
            type: number
            minimum: 0
            default: 0.15
            description: Relative standard deviation of the wave numbers (0 = one spectral shell).
          cone_half_angle_deg:
            type: ["number", "null"]
            exclusiveMinimum: 0
            maximum: 90
            default: null
            description: >-
              Wave directions within this angle of the bone's principal axis (plates across it: z in
              the world frame, the centreline's tangent in the centreline frame); null = no cone.
          girdle_half_angle_deg:
            type: ["number", "null"]
            exclusiveMinimum: 0
            maximum: 90
            default: null
            description: >-
              Wave directions within this angle of the plane across the principal axis (struts and
              plates along it; smaller = more anisotropic); null = no girdle. Not with a cone.
          frame:
            type: string
            enum: [world, centreline]
            default: world
            description: >-
              Where Eq. (1) is drawn: `world` (axes of the bone sheet's frame, about the bone's box
              centre; principal axis z) or `centreline` (arc length along the bone's centreline and
              two cross-section coordinates, volume-preserving: the structure bends with a rib).
          thickness_target_mm:
            type: number
            exclusiveMinimum: 0
            default: 0.15
            description: Target thickness T* of the above_target rule.
          keep_fraction:
            type: ["number", "null"]
            exclusiveMinimum: 0
            maximum: 1
            default: 0.40
            description: Fraction s of each strut's thickness the proportional rule keeps (null = T* / median T).
          bv_tv_target_pct:
            type: ["number", "null"]
            exclusiveMinimum: 0
            exclusiveMaximum: 100
            default: null
            description: >-
              BV/TV (%) the thin stage scales its move to (over the inner surface's interior; the
              bone sheet's column of the same name overrides it per bone); null = the rule as it is.
          conn_d_target_mm3:
            type: ["number", "null"]
            exclusiveMinimum: 0
            default: null
            description: >-
              Conn.D (per TV) the tune stage cuts the thinnest necks down to; null = no tuning (tuning
              only lowers Conn.D: the field sets how much there is).
          extent_range_mm:
            type: array
            items: {type: number, exclusiveMinimum: 0}
            minItems: 2
            maxItems: 2
            default: [3.0, 1000.0]
            description: >-
              Plausible largest extent of a bone of the type (mm, the longest edge of its box): prepare
              refuses a bone outside it, naming the likely cause (metres read as mm are 1000 x too small).
      # per type from the calibrate rule (2026-12-21, seed 20261214, 0.07 mm thinning grid; what
      # each reached on its cube of bone: docs/performance.md). The sternum's is the rule's choice
      # at 0.57 mm, not its 0.55 (BS/BV 23.12 there, 0.1 % over), s 0.27 (the whole bone's BV/TV
      # reads 2.5 points above its cube's), and without its Conn.D target (4.5 untuned is inside;
      # tune took 4 min a round on a 35 % sternum). Vertebrae, ribs and clavicles: the girdle
      # calibration of 2026-12-21 (girdle 50 or 60 deg, w 0.05, D0 0.6/0.7, s 0.30-0.40; 24 builds,
      # 517 s): 6/6 on the cube each. The vertebra's 50 deg girdle, not the rule's 60 (the same
      # metrics on the grid, and at 60 only 67 % of a 35 % T6's cubes had their axis within 20 deg
      # of z), at L 0.62 (at 0.6425 the 35 % T6 read Tb.Th 0.173, over 0.17); the rib's at L 0.62, not the rule's 0.5875 with a Conn.D target of 3.5 (untuned the
      # 35 % rib read 5.24 there; L^-3 brings it to about 4.6 without tune's minutes a round). The
      # rib's and clavicle's girdle is 40 deg since 2026-12-24: at 50, 62-67 % of 48 fabric cubes of
      # a full-size rib had their main axis within 20 deg of the tangent (issue 16 asks 80 %); at 40,
      # 92 % on the full-size rib_L2, its six metrics inside and within 4 % of 50's (docs/structure.md)
      vertebra:
        $ref: "#/$defs/bone_type"
        default: {wavelength_mm: 0.62, spectral_width: 0.05, cone_half_angle_deg: null, girdle_half_angle_deg: 50, volume_fraction: 0.7, keep_fraction: 0.30}
        description: "Vertebrae (T1-T12, L1-L5; struts along z, superior-inferior)."
      rib:
        $ref: "#/$defs/bone_type"
        default: {frame: centreline, wavelength_mm: 0.62, spectral_width: 0.05, cone_half_angle_deg: null, girdle_half_angle_deg: 40, volume_fraction: 0.6, keep_fraction: 0.40}
        description: Ribs (struts along the rib, in its centreline frame).
      sternum:
        $ref: "#/$defs/bone_type"
        default: {wavelength_mm: 0.57, spectral_width: 0.05, cone_half_angle_deg: 45, volume_fraction: 0.7, keep_fraction: 0.27}
        description: The sternum.
      clavicle:
        $ref: "#/$defs/bone_type"
        default: {frame: centreline, wavelength_mm: 0.62, spectral_width: 0.05, cone_half_angle_deg: null, girdle_half_angle_deg: 40, volume_fraction: 0.6, keep_fraction: 0.40}
        description: Clavicles (as ribs).
      scapula:
        $ref: "#/$defs/bone_type"
        default: {wavelength_mm: 0.65, spectral_width: 0.05, cone_half_angle_deg: null, volume_fraction: 0.7, keep_fraction: 0.30}
        description: Scapulae.
required: [bone_sheet]
$defs:
  bone_type:
    type: object
    additionalProperties: false
    description: One bone type's own settings, over those of bone_types.default.
    properties:
      volume_fraction: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, description: As in bone_types.default.}
      wavelength_mm: {type: number, exclusiveMinimum: 0, description: As in bone_types.default.}
      spectral_width: {type: number, minimum: 0, description: As in bone_types.default.}
      cone_half_angle_deg: {type: ["number", "null"], exclusiveMinimum: 0, maximum: 90, description: As in bone_types.default.}
      girdle_half_angle_deg: {type: ["number", "null"], exclusiveMinimum: 0, maximum: 90, description: As in bone_types.default.}
      frame: {type: string, enum: [world, centreline], description: As in bone_types.default.}
      thickness_target_mm: {type: number, exclusiveMinimum: 0, description: As in bone_types.default.}
      keep_fraction: {type: ["number", "null"], exclusiveMinimum: 0, maximum: 1, description: As in bone_types.default.}
      conn_d_target_mm3: {type: ["number", "null"], exclusiveMinimum: 0, description: As in bone_types.default.}
      extent_range_mm: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2, description: As in bone_types.default.}
      bv_tv_target_pct: {type: ["number", "null"], exclusiveMinimum: 0, exclusiveMaximum: 100, description: As in bone_types.default.}
