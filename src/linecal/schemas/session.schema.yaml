$schema: "https://json-schema.org/draft/2020-12/schema"
$id: "linecal/session.schema.yaml"
title: session.yaml (session data contract, format 1, revision 2)
description: >
  Metadata of one calibration session (one repeated calibration of one lens).
  The reference is docs/session-format.md; unknown keys are an error except
  under `extra`. Revision 2 adds the optional `mount` block.
type: object
additionalProperties: false
required: [format, lens, session, nominal_focal_length_mm, sensor, turntable, source]
properties:
  format:
    description: Version of the session data contract.
    const: 1
  # a name pattern ends in $(?!\n): Python's $ (jsonschema's re.search) also matches
  # before a final newline, the lookahead refuses that; ECMA-262's $ is the end alone
  lens:
    description: Lens label; sessions with the same label are repeats of one lens.
    type: string
    pattern: "^[A-Za-z0-9._-]+$(?!\\n)"
  session:
    description: Session id, unique within its lens.
    type: string
    pattern: "^[A-Za-z0-9._-]+$(?!\\n)"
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
      row_offset_px:
        description: >
          Revision 3, optional: v_row - cy of an area sensor's row used as the line, px
          (its view plane is tilted by atan(row_offset_px / fy)).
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
      head:
        description: >
          Revision 3, optional: pan_over_tilt (the tilt axis rides on the pan, the pan
          axis stays vertical) or tilt_over_pan (the pan axis tilts with the camera);
          absent means the paper's assumption.
        enum: [pan_over_tilt, tilt_over_pan]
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
        description: >
          Edge positions of the stripe in mm from its centre, ascending, when the
          board is known (every stripe printed with this layout).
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
  mount:
    description: >
      How the camera sits on the turntable (revision 2): sessions with the same
      id share one lens and one mounting (not re-mounted in between) and are
      calibrated jointly, as one rig.
    type: object
    additionalProperties: false
    required: [id]
    dependentRequired:
      axis_offset_mm: [axis_offset_sigma_mm]
      axis_offset_sigma_mm: [axis_offset_mm]
    properties:
      id:
        description: >
          Mount id: letters, digits, '.', '_' and '-' (not '.' or '..'); its results
          go to results/mounts/<id>/.
        type: string
        pattern: "^(?!\\.\\.?$)[A-Za-z0-9._-]+$(?!\\n)"
      axis_offset_mm:
        description: >
          Hand-measured prior [x, z], mm: the projection centre in the turntable
          head frame (z toward the board at pan 0, x along +u across it).
        type: array
        items: {type: number}
        minItems: 2
        maxItems: 2
      axis_offset_sigma_mm:
        description: >
          1-sigma of axis_offset_mm, mm, > 0: one value for both coordinates or
          [x, z].
        oneOf:
          - {type: number, exclusiveMinimum: 0}
          - type: array
            items: {type: number, exclusiveMinimum: 0}
            minItems: 2
            maxItems: 2
  extra:
    description: Free-form rig metadata.
    type: object
