$schema: "https://json-schema.org/draft/2020-12/schema"
description: >-
  One row of the bone sheet (TSV, like a sample sheet): a bone's name, type and outer cortical
  surface. The types here are the only ones bonepipe knows.
type: object
additionalProperties: false
properties:
  name:
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
    description: Unique bone name (used in paths, logs and seeds).
  type:
    type: string
    enum: [vertebra, rib, sternum, clavicle, scapula]
    description: Bone type; selects the structure settings (bone_types) and the empirical ranges.
  path:
    type: string
    minLength: 1
    description: Outer cortical surface (STL, PLY or OBJ, each optionally gzipped, e.g. `.obj.gz`), or `builtin` for a bone of the built-in torso.
  units:
    type: string
    enum: [mm, m]
    description: Units of the surface's coordinates.
  axes:
    type: string
    pattern: "^$|^(?=.*[LRlr])(?=.*[APap])(?=.*[SIsi])[LRAPSIlrapsi]{3}$"
    description: >-
      Optional column: the frame of the surface's coordinates as an orientation code, the
      directions +x, +y, +z point to (empty: LAS, the built-in torso's: x to the patient's left,
      y anterior, z superior; e.g. LPS for DICOM-derived meshes). Sets the label volume's NIfTI
      affine and the torso figure's view; the structure is drawn in the file's own coordinates.
  bv_tv_target_pct:
    type: string
    pattern: "^$|^([1-9]|[1-9][0-9])([.][0-9]+)?$"
    description: >-
      Optional column: the BV/TV (%, 1-99) this bone is thinned to, over its type's
      bv_tv_target_pct (empty: the type's).
required: [name, type, path, units]
