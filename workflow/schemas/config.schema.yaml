$schema: "https://json-schema.org/draft/2020-12/schema"
description: morphlib workflow configuration
type: object
properties:
  datasets:
    type: array
    items: {type: string}
    minItems: 1
    description: datasets to run (keys of `catalogue`)
  dataset_root:
    type: string
  seed:
    type: integer
    minimum: 0
  procedural:
    type: object
    properties:
      n_models: {type: integer, minimum: 10, maximum: 1000}
      n_heldout: {type: integer, minimum: 0, maximum: 5000}
    required: [n_models, n_heldout]
    additionalProperties: false
  align:
    type: object
    properties:
      reference: {type: integer, minimum: 0}
    required: [reference]
    additionalProperties: false
  rank_fit:
    type: object
    properties:
      fit_fraction: {type: number, exclusiveMinimum: 0, maximum: 1}
    required: [fit_fraction]
    additionalProperties: false
  catalogue:
    type: object
    additionalProperties:
      type: object
      properties:
        path: {type: string}
        procedural: {type: string}
        up: {type: string, enum: ["x", "y", "z", "-x", "-y", "-z"]}
      oneOf:
        - required: [path]
        - required: [procedural]
required: [datasets, dataset_root, seed, procedural, align, rank_fit, catalogue]
