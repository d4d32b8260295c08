$schema: "https://json-schema.org/draft/2020-12/schema"
description: bonepipe configuration
type: object
properties:
  bone_sheet: {type: string, description: "TSV with columns name, type, path, units"}
  include: {type: array, items: {type: string}, default: []}
  torso_scale: {type: number, exclusiveMinimum: 0, default: 1.0}
  seed: {type: integer, minimum: 0}
  targets: {type: string, description: "YAML of empirical ranges per bone type"}
  cortical_thickness_mm: {type: number, exclusiveMinimum: 0}
  voxel_size_mm: {type: number, exclusiveMinimum: 0}
  field:
    type: object
    properties:
      samples_per_mm: {type: number, exclusiveMinimum: 0}
      buffer_mm: {type: number, minimum: 0}
      n_waves: {type: integer, minimum: 1}
      restrict_to_bone: {type: boolean, default: true}
    required: [samples_per_mm, buffer_mm, n_waves]
  thin:
    type: object
    properties:
      mode: {type: string, enum: [proportional, above_target]}
      sdf_rays: {type: integer, minimum: 1}
      sdf_cone_deg: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 180}
      spacing_mm: {type: number, exclusiveMinimum: 0}
    required: [mode, sdf_rays, sdf_cone_deg, spacing_mm]
  validate:
    type: object
    properties:
      sdf_rays: {type: integer, minimum: 0}
      n_subvolumes: {type: integer, minimum: 0}
      subvolume_mm: {type: number, exclusiveMinimum: 0}
      subvolume_voxel_mm: {type: number, exclusiveMinimum: 0}
      sample_mm: {type: number, exclusiveMinimum: 0}
    required: [sdf_rays, n_subvolumes, subvolume_mm, subvolume_voxel_mm, sample_mm]
  report:
    type: object
    properties:
      closeup_mm: {type: number, exclusiveMinimum: 0}
    required: [closeup_mm]
  bone_types:
    type: object
    properties:
      default: {$ref: "#/definitions/bone_type"}
      vertebra: {$ref: "#/definitions/bone_type"}
      rib: {$ref: "#/definitions/bone_type"}
      sternum: {$ref: "#/definitions/bone_type"}
      clavicle: {$ref: "#/definitions/bone_type"}
      scapula: {$ref: "#/definitions/bone_type"}
    required: [default]
    additionalProperties: false
required: [bone_sheet, targets, seed, cortical_thickness_mm, voxel_size_mm, field, thin, validate, report, bone_types]
definitions:
  bone_type:
    type: object
    properties:
      volume_fraction: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      wavelength_mm: {type: number, exclusiveMinimum: 0}
      spectral_width: {type: number, minimum: 0}
      cone_half_angle_deg: {type: ["number", "null"], exclusiveMinimum: 0, maximum: 90}
      thickness_target_mm: {type: number, exclusiveMinimum: 0}
      keep_fraction: {type: number, exclusiveMinimum: 0, maximum: 1}
    additionalProperties: false
