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
  upsample:
    type: object
    properties:
      max_size: {type: integer, minimum: 0}
      preference:
        description: Affinity Propagation preference (both clusterings of Sec. 3.2); median or minimum of the similarities, a number, or null (defaults.AP_PREFERENCE)
        anyOf:
          - {type: number}
          - {type: "null"}
          - {type: string, enum: [median, minimum]}
      similarity:
        type: string
        enum: [distance, squared]
        default: distance
        description: "Affinity Propagation similarity from Eq. 1: -d̄ (distance) or -d̄² (squared); defaults.AP_SIMILARITY"
      damping: {type: number, minimum: 0.5, exclusiveMaximum: 1, default: 0.9, description: Affinity Propagation damping (defaults.AP_DAMPING)}
      threads: {type: integer, minimum: 1, default: 1, description: processes of one upsampling job}
    required: [max_size]
    additionalProperties: false
  path:
    type: object
    properties:
      variant: {type: string, enum: [paper, discrete, neighbourhood, chain, follow]}
      solver: {type: string, enum: [fast, cvxpy]}
      max_iterations: {type: integer, minimum: 1}
      tol: {type: number, minimum: 0}
    required: [variant, solver]
    additionalProperties: false
  interpolation:
    type: object
    properties:
      frames: {type: integer, minimum: 2}
      eps: {type: number, exclusiveMinimum: 0}
      gamma: {type: number, exclusiveMinimum: 0}
      iterations: {type: integer, minimum: 1}
      time_spacing: {type: string, enum: [uniform, distance]}
      weights: {type: string, enum: [gaussian, bspline, linear]}
      start: {type: string, enum: [linear, blend, previous]}
      tol: {type: ["number", "null"], minimum: 0}
      relative_tol: {type: boolean}
    required: [frames, eps, gamma]
    additionalProperties: false
  evaluation:
    type: object
    properties:
      methods:
        type: array
        items: {type: string, enum: [datadriven, arap, poisson, linear, spacetime, morphomatics-dcm, morphomatics-fcm]}
        minItems: 1
        uniqueItems: true
      optional_methods:
        description: peer-library methods added to `methods` when their extra is installed (pip install 'morphlib[peers]'), skipped otherwise
        type: array
        items: {type: string, enum: [morphomatics-dcm, morphomatics-fcm]}
        uniqueItems: true
      plausibility:
        type: object
        properties:
          pairs: {type: integer, minimum: 1}
          keep_every: {type: integer, minimum: 2}
        required: [pairs]
      fidelity:
        type: object
        properties:
          pairs: {type: integer, minimum: 1}
          gap: {type: integer, minimum: 2}
        required: [pairs, gap]
    required: [methods, plausibility, fidelity]
  transfer:
    type: object
    properties:
      lambda: {type: number, exclusiveMinimum: 0}
      methods:
        type: array
        items: {type: string, enum: [datadriven, arap, poisson, linear]}
        uniqueItems: true
      experiments:
        type: object
        propertyNames: {pattern: "^[A-Za-z0-9_.]+$"}
        additionalProperties:
          type: object
          properties:
            database: {type: string}
            input: {type: string}
            source: {type: ["integer", "string"]}
            target: {type: ["integer", "string"]}
            landmarks: {type: string}
          required: [database, input, source, target, landmarks]
          additionalProperties: false
    required: [lambda, methods, experiments]
  realism:
    type: object
    description: the visible plausibility protocol (rule evaluate_realism)
    properties:
      pairs_per_class: {type: integer, minimum: 1}
      frames: {type: integer, minimum: 3}
      variants:
        type: array
        items: {type: string, enum: [paper, discrete, neighbourhood, chain, follow]}
        uniqueItems: true
      protocols:
        description: the motion-aware protocols beside the dense one (rule evaluate_protocol)
        type: array
        items: {type: string, enum: [sparse, gap, cross]}
        uniqueItems: true
      protocol_pairs: {type: integer, minimum: 1, description: pairs of the gap and cross protocols}
      protocol_per_class: {type: integer, minimum: 1, description: sparse pairs per distance class}
      protocol_variants:
        description: path variants of the motion-aware protocols
        type: array
        items: {type: string, enum: [paper, discrete, neighbourhood, chain, follow]}
        uniqueItems: true
      baselines:
        description: methods beside the path variants; `captured` is the recorded motion itself (sequence datasets), a yardstick rather than a competitor
        type: array
        items: {type: string, enum: [linear, poisson, arap, spacetime, captured, morphomatics-dcm, morphomatics-fcm]}
        minItems: 1
        uniqueItems: true
      optional_baselines:
        description: peer-library methods added to `baselines` when their extra is installed, skipped otherwise
        type: array
        items: {type: string, enum: [morphomatics-dcm, morphomatics-fcm]}
        uniqueItems: true
    required: [pairs_per_class, frames, variants, baselines]
    additionalProperties: false
  benchmark:
    type: object
    description: speed benchmark (rule benchmark_speed)
    properties:
      datasets:
        type: array
        items: {type: string}
        minItems: 1
        description: catalogue datasets in order of preference; the first available one is used, else the first of `datasets`
      quick:
        type: boolean
        description: smaller icosphere, no rows on the dataset's mesh, one cvxpy run per path
    required: [datasets, quick]
    additionalProperties: false
  catalogue:
    type: object
    additionalProperties:
      type: object
      properties:
        path: {type: string}
        procedural: {type: string}
        up: {type: string, enum: ["x", "y", "z", "-x", "-y", "-z"]}
        view:
          type: object
          properties:
            azimuth: {type: number}
            elevation: {type: number}
          additionalProperties: false
        sequence:
          type: array
          items: {type: integer, minimum: 0}
          minItems: 2
          maxItems: 2
        experiments:
          type: array
          items:
            type: object
            properties:
              name: {type: string, pattern: "^[A-Za-z0-9_.]+$"}
              source: {type: ["integer", "string"]}
              target: {type: ["integer", "string"]}
            required: [name]
            dependentRequired:
              source: [target]
              target: [source]
        protocols:
          type: array
          items: {type: string, enum: [plausibility, fidelity, realism]}
        realism:
          type: object
          properties:
            sequence:
              type: array
              items: {type: integer, minimum: 0}
              minItems: 2
              maxItems: 2
            cross: {type: string, description: another recording of the character (catalogue name), the database of the cross protocol}
            cycle: {type: integer, minimum: 2, description: frames of one cycle of a cyclic motion (the phase of a reference is counted forward from the source's)}
          additionalProperties: false
      oneOf:
        - required: [path]
        - required: [procedural]
required: [datasets, dataset_root, seed, procedural, align, rank_fit, upsample, path, interpolation, evaluation,
           realism, transfer, benchmark, catalogue]
additionalProperties: false
