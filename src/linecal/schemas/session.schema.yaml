$schema: "https://json-schema.org/draft/2020-12/schema"
$id: "linecal/session.schema.yaml"
title: session.yaml (session data contract, format 1)
description: >
  Metadata of one calibration session (one repeated calibration of one lens).
  The reference is shared/spec/session-format.md; unknown keys are an error
  except under `extra`.
type: object
additionalProperties: false
required: [format, lens, session, nominal_focal_length_mm, sensor, turntable, source]
properties:
  format:
    description: Version of the session data contract.
    const: 1
  lens:
    description: Lens label; sessions with the same label are repeats of one lens.
    type: string
    pattern: "^[A-Za-z0-9._-]+$"
  session:
    description: Session id, unique within its lens.
    type: string
    pattern: "^[A-Za-z0-9._-]+$"
  nominal_focal_length_mm:
    description: Focal length printed on the lens, mm.
    type: number
    exclusiveMinimum: 0
  sensor:
    type: object
    additionalProperties: false
    required: [pixels, pixel_pitch_um]
    properties:
      pixels:
        description: Samples per line capture.
        type: integer
        minimum: 16
        maximum: 65536
      pixel_pitch_um:
        description: Centre-to-centre pixel spacing, micrometres.
        type: number
        exclusiveMinimum: 0
      image_center_px:
        description: Image centre u_m, px; default (pixels - 1) / 2.
        type: number
  turntable:
    type: object
    additionalProperties: false
    required: [step_deg]
    properties:
      step_deg:
        description: Pan step alpha of Section 3.3, degrees.
        type: number
        exclusiveMinimum: 0
      accuracy_deg:
        description: 1-sigma error of one pan reading, degrees.
        type: number
        minimum: 0
  board:
    type: object
    additionalProperties: false
    properties:
      stripe_height_mm:
        type: number
        exclusiveMinimum: 0
      segment_lengths_mm:
        type: array
        items: {type: number, exclusiveMinimum: 0}
      distance_mm:
        description: Approximate distance from the pan axis to the board, mm.
        type: number
        exclusiveMinimum: 0
      layout_mm:
        description: Edge positions of the stripe in mm from its centre, when known.
        type: array
        items: {type: number}
  source:
    description: How the session was made.
    enum: [synthetic, measured]
  captured:
    description: Capture date (a YAML date or a string).
    type: string
  notes:
    type: string
  extra:
    description: Free-form rig metadata.
    type: object
