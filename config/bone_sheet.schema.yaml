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
    description: Outer cortical surface (STL, PLY or OBJ), or `builtin` for a bone of the built-in torso.
  units:
    type: string
    enum: [mm, m]
    description: Units of the surface's coordinates.
required: [name, type, path, units]
