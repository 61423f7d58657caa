$schema: "https://json-schema.org/draft/2020-12/schema"
$id: "linecal/config.schema.yaml"
title: linecal workflow configuration (config/config.yaml)
description: Every key, its type, its default and what it does.
type: object
$defs:
  flat_field:
    type: object
    additionalProperties: false
    description: >
      Flat and dark captures written as flat.png / dark.png (session format revision 2),
      made when flat_rows > 0.
    properties:
      flat_rows:
        type: integer
        minimum: 0
        description: Captures of a uniformly lit white target through the same lens (0 = no flat.png).
      dark_rows:
        type: integer
        minimum: 0
        description: Captures with the lens capped (0 = no dark.png); needs flat_rows > 0.
      white_level:
        type: number
        exclusiveMinimum: 0
        maximum: 1
        description: The white target at the image centre, fraction of full scale; default 0.7.
additionalProperties: false
properties:
  data_dir:
    type: string
    description: >
      Data root; every folder below it that holds a session.yaml is one session, named by
      its path below the root (results/sessions/<that path>/). The tables and the figures
      across sessions always describe the sessions under the current data root; a results
      folder holds the results of one data root (a run with another is refused: give it its
      own results_dir, or run part of this root with `sessions`).
    default: data
  results_dir:
    type: string
    description: Where results go (sessions/, tables/, figures/); one data root per results folder.
    default: results
  sessions:
    type: [string, array, "null"]
    items: {type: string}
    description: >
      Run only the sessions whose path below data_dir matches one of these shell-style
      patterns (fnmatch; `*` also matches `/`), e.g. `lab/*` or [lab/16mm-*, synthetic/06mm/s01];
      null = every session. The other sessions' results are left as they are (never
      recomputed); the tables and figures across sessions are rebuilt after the run from
      every session under the data root whose result is current, the others listed in
      failed_sessions as not run.
    default: null
  simulate:
    type: boolean
    description: Generate the built-in synthetic sessions into <data_dir>/<simulation.folder>/.
    default: true
  session_jobs:
    type: string
    enum: [one, stages]
    description: >
      How a session's stages run. "one": one job per session (rule session) runs
      extract_edges, solve_paper, fit_mrcal, calibration and certificate one after
      another in one process, each still reading its input files and writing its
      output files, log, provenance and timing (results/benchmarks/rules/<stage>/); the
      libraries are imported once and Snakemake schedules one job instead of five.
      "stages": one job per stage (rules extract_edges, solve_paper, fit_mrcal,
      calibration, certificate), e.g. to rerun or submit one stage alone. A stage's
      failure is recorded alike (results/failed/<session>/<stage>.yaml, the error's
      file, problem and fix in the stage's log); with "one" the failed job leaves none
      of the session's results, with "stages" the stages before the failed one keep
      theirs.
    default: one
  session_figures:
    type: boolean
    description: >
      Draw the four figures of every session (results/figures/sessions/<session>/) in a
      run of the workflow, one job per lens folder (the sessions of one parent folder;
      not in a run of selected sessions, config `sessions`). Off: the target `figures`
      (`snakemake --cores 2 figures`) draws them whatever this says.
    default: true
  warm_jobs:
    type: boolean
    description: >
      On a local run, fork the jobs of rule session and the figure jobs from one warm
      process (linecal.workflow.warm: started when the run starts, ended with it) that
      has imported their libraries and loaded numba's cached kernels once, instead of
      each job starting its own interpreter: the same results, less CPU per job. A job
      that cannot reach it runs in its own process; cluster runs never use it.
    default: true
  iteration_tables_session:
    type: [string, "null"]
    description: >
      Session path (relative to data_dir) shown in Tables 2-3; null = the first built-in
      synthetic session (under simulation.folder) in sorted order whose paper solve converged,
      else the first such session of any kind. The tables name the session and why.
    default: null
  paper_edges:
    type: string
    enum: [subpixel, pixel]
    description: >
      Edges fed to the paper's solver: subpixel (sub-pixel edges, interpolated crossings) or
      pixel (the paper as published: pixel-level edges, crossing at the nearest capture).
    default: subpixel
  edges:
    type: object
    description: Edge extraction settings (EdgeSettings in src/linecal/edges.py).
    default: {}
    additionalProperties: false
    properties:
      gradient_sigma_px: {type: number, exclusiveMinimum: 0, default: 1.0, description: Gaussian-derivative filter along rows.}
      noise_factor: {type: number, minimum: 0, default: 6.0, description: Detection threshold, x the row's robust (MAD) gradient noise.}
      strongest_fraction: {type: number, minimum: 0, default: 0.1, description: Detection threshold, x the row's strongest gradient.}
      min_contrast: {type: number, minimum: 0, default: 0.02, description: Smallest step height, fraction of full scale.}
      window_half_px: {type: integer, minimum: 1, default: 8, description: Half width w of the fit window (j - w .. j + w).}
      neighbour_margin_px: {type: number, minimum: 0, default: 2.5, description: Window samples kept this far from a neighbouring edge's peak.}
      width_guess_px: {type: number, exclusiveMinimum: 0, default: 1.0, description: Initial blur s of the step fit.}
      width_max_px: {type: number, exclusiveMinimum: 0, default: 5.0, description: Fits with a wider blur s are rejected.}
      max_shift_px: {type: number, exclusiveMinimum: 0, default: 1.5, description: Fits that move the edge farther from the gradient peak are rejected.}
      max_rel_rms: {type: number, exclusiveMinimum: 0, default: 0.1, description: Fits with rms over step height larger are rejected.}
      max_iterations: {type: integer, minimum: 1, default: 30, description: Levenberg-Marquardt iterations of the step fit.}
      block_pixels: {type: integer, minimum: 1, default: 2097152, description: Rows x pixels made float at a time (memory, not results).}
      saturation_level: {type: number, exclusiveMinimum: 0, default: 0.99, description: Samples at or above this fraction of full scale are saturated.}
      saturated_fraction: {type: number, minimum: 0, default: 0.5, description: A stripe with more saturated samples than this is refused.}
      min_reference_edges: {type: integer, minimum: 1, default: 4, description: Edges a stripe's reference capture must show.}
      gate_fraction: {type: number, exclusiveMinimum: 0, default: 0.4, description: Tracking gate, x the local edge spacing.}
      gate_max_px: {type: number, exclusiveMinimum: 0, default: 10.0, description: Largest tracking gate.}
      motion_terms: {type: integer, minimum: 1, maximum: 9, default: 5, description: "Terms of the sweep's motion model h(a), a = atan((u - u_m) / fx_guess): h(a) + pan is constant along one edge."}
      motion_accept_fraction: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.5, description: Links this close to their prediction (x the gate) teach the motion model.}
      motion_prior_moves: {type: number, minimum: 0, default: 10.0, description: "The nominal pinhole's weight in the motion model, in typical moves."}
      link_tolerance_fraction: {type: number, exclusiveMinimum: 0, maximum: 0.5, default: 0.3, description: "A link whose azimuth jumps by more (x the spacing of neighbouring edges) is cut; fragments within it are joined."}
      max_missed: {type: integer, minimum: 0, default: 3, description: Captures a track may miss before it ends.}
      min_track_obs: {type: integer, minimum: 1, default: 3, description: Shorter tracks (not in the reference capture) are dropped.}
      crossing_side_captures: {type: integer, minimum: 1, default: 3, description: Captures on each side of u_m in the local crossing fit (at least).}
      crossing_half_window_px: {type: number, exclusiveMinimum: 0, default: 4.0, description: Or every capture within this of u_m where there are more (fine strides).}
  mrcal_fit:
    type: object
    description: >
      Settings of the generalised mrcal line-projection fit (FitSettings in
      src/linecal/linefit/settings.py).
    default: {}
    additionalProperties: false
    properties:
      lensmodel:
        type: string
        enum: [LENSMODEL_OPENCV4, LENSMODEL_OPENCV8]
        default: LENSMODEL_OPENCV4
        description: OPENCV4 is the paper's eq. 15 (k1, k2); OPENCV8 adds k3-k6 for a lens it cannot describe.
      turntable_periods_deg:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        default: []
        description: Periods (pan reading, deg) of periodic turntable errors to fit, e.g. one worm revolution.
      systematic_pan_shapes: {type: integer, minimum: 0, maximum: 6, default: 3, description: "Smooth systematic turntable errors the stated fx, u0 sigmas carry: Legendre shapes P1..Pn of turntable.accuracy_deg over the sweep, each added to the readings and the fit's response taken as one sigma (a gear's periodic error, a scale error: no angle measurement sees them). 0: the turntable's error is random from capture to capture."}
      systematic_pan_estimate: {enum: [auto, true, false], default: auto, description: "true: estimate the amplitudes of those Legendre shapes (P1..Pn, n = systematic_pan_shapes) jointly with the other globals after the fit's stage A, each with its prior (normal, sigma turntable.accuracy_deg at the sweep's ends): the pan reading corrected by them, their uncertainty in the fit's covariance instead of the allowance (mrcal.yaml turntable.legendre_shapes). false: not estimated, the allowance carries them. auto (the default): true for a session whose session.yaml states turntable.head: pan_over_tilt (revision 3), false for every other (format-1 and revision-2 sessions fitted as before; linefit.settings.estimates_shapes)."}
      systematic_psi_flip: {type: boolean, default: false, description: "Experimental: where a systematic shape at its 1-sigma size may change stage B0's decision to free the stripes' psi_s, add the probability-weighted jump to the psi-free solution to the allowance (each such shape and sign refitted: several times the fit's CPU; the jump depends on the refit's iteration cap, docs/benchmarks/accuracy.md allowance regions). false: the linear allowance."}
      unstated_head: {type: string, enum: [warn, widen], default: widen, description: "Tilts logged differently per stripe and no turntable.head stated (linecal.head): widen (the default: the warning, and the fx cos(tilt) bias a pan_over_tilt head would leave, mrcal.yaml unstated_head_px, by which the answer of record's sigmas are widened), or warn (the warning only, the paper's plane's sigmas as in revision 2)."}
      outlier_k: {type: number, exclusiveMinimum: 0, default: 5.0, description: Reject residuals above k robust (MAD) sigmas.}
      max_outlier_rounds: {type: integer, minimum: 0, default: 6, description: Rounds of rejection and refit.}
      min_edge_observations: {type: integer, minimum: 1, default: 3, description: Edges seen fewer times are not used.}
      fit_axis_offset_z: {type: string, enum: [auto, fit, hold], default: auto, description: Projection centre offset along the optical axis; auto holds it where the data cannot fix it.}
      fit_axis_offset_x: {type: string, enum: [auto, fit, hold], default: auto, description: The same, sideways.}
      pan_noise: {type: string, enum: [auto, none], default: auto, description: auto - per-capture pan errors when session.yaml states accuracy_deg.}
      psi_prior_deg: {type: number, exclusiveMinimum: 0, default: 10.0, description: "Prior (sigma) on the board's common yaw against facing its edges (Section 3.2's set-up), deg."}
      psi_stripe_sigma_deg: {type: number, exclusiveMinimum: 0, default: 0.5, description: "Each stripe's normal against the board's common yaw (a flat printed board), deg."}
      psi_free_offset_sigmas: {type: number, exclusiveMinimum: 0, default: 3.0, description: "Board normals are fitted where the axis offset differs from 0 by more than this many sigmas (of the data's noise and of the systematic allowance's smooth turntable error)."}
      range_fx_rel: {type: number, exclusiveMinimum: 0, default: 0.05, description: Plausible range of fx for the observability check, relative.}
      range_u0_rel: {type: number, exclusiveMinimum: 0, default: 0.05, description: Plausible range of u0, of the sensor length.}
      range_distortion: {type: number, exclusiveMinimum: 0, default: 0.5, description: Plausible range of the distortion coefficients.}
      range_offset_rel: {type: number, exclusiveMinimum: 0, default: 0.05, description: Plausible range of c_z, of the board distance.}
      range_offset_x_mm: {type: number, exclusiveMinimum: 0, default: 5.0, description: Plausible range of c_x (a lens mount centred on the pan axis), mm.}
      range_turntable_deg: {type: number, exclusiveMinimum: 0, default: 0.01, description: Plausible range of the periodic turntable terms, deg.}
      band_points: {type: integer, minimum: 2, default: 50, description: Points of the distortion band in mrcal.yaml.}
      max_iterations: {type: integer, minimum: 1, default: 30, description: Levenberg-Marquardt iterations per solve.}
      max_nfev: {type: integer, minimum: 1, default: 100, description: least_squares evaluations of a trust-region solve (the first stage, the search's polish).}
      stage_a_max_observations: {type: integer, minimum: 1, default: 60000, description: The first stage fits every n-th capture beyond this many observations.}
      global_search: {type: string, enum: [auto, always, never], default: auto, description: "Global search over the board yaw; auto where the data fix the stripes' common yaw worse than search_yaw_sigma_deg."}
      search_yaw_sigma_deg: {type: number, exclusiveMinimum: 0, default: 0.5, description: The yaw uncertainty (deg) above which auto searches.}
      search_yaw_range_deg: {type: number, exclusiveMinimum: 0, default: 10.0, description: The search grid spans +- this about the start, deg.}
      search_yaw_points: {type: integer, minimum: 1, default: 11, description: Points of the yaw grid.}
      search_max_observations: {type: integer, minimum: 1, default: 40000, description: The search fits every n-th capture beyond this many observations.}
      search_polish_chi2: {type: number, exclusiveMinimum: 0, default: 25.0, description: Profile minima within this chi-square of the best are polished by the full fit.}
      search_polish_max: {type: integer, minimum: 1, default: 3, description: At most this many minima polished.}
      cross_validation: {type: boolean, default: true, description: "Split-half cross-validation: the fit of odd stripes against that of even ones."}
      cv_threshold_sigma: {type: number, exclusiveMinimum: 0, default: 3.0, description: The halves are flagged where their projections differ by more than this many sigmas.}
      cv_points: {type: integer, minimum: 2, default: 101, description: Pixels across the sensor where the halves' projections are compared.}
      mount_distance_sigma_mm: {type: number, exclusiveMinimum: 0, default: 5.0, description: "A mount's joint fit: 1-sigma of each session's stated board.distance_mm (its prior), mm."}
      board_layout_sigma_mm: {type: number, exclusiveMinimum: 0, default: 0.01, description: "A mount's joint fit: 1-sigma of each printed edge position of board.layout_mm (the print's accuracy), mm."}
      use_board_layout: {type: boolean, default: true, description: "A mount's joint fit: tie each session's bearings and distance to board.layout_mm where the session states it."}
  paper_solver:
    type: object
    default: {}
    additionalProperties: false
    description: >
      The paper's model (eqs. 5, 15) solved by least squares, started from the paper's
      Section 2.2/2.4 rounds, which are recorded for Tables 2-3 (see linecal.paper).
    properties:
      rel_tol:
        type: number
        exclusiveMinimum: 0
        description: The paper's stop rule on its rounds, relative change of every parameter (0.5 %); reported, not decisive.
        default: 0.005
      max_rounds:
        type: integer
        minimum: 1
        description: Rounds within which the paper's rule must be met (the paper - 15); reported as stop_rule.met.
        default: 15
      history_rounds:
        type: integer
        minimum: 1
        description: Section 2.2 and 2.4 rounds recorded for Tables 2-3 (the paper shows 10).
        default: 10
      tan_theta0_bounds:
        type: array
        items: {type: number}
        minItems: 2
        maxItems: 2
        description: Search interval of the golden-section / parabolic search for tan(theta0) (eq. 11).
        default: [-0.2, 0.2]
      distortion_step:
        type: string
        enum: [literal, affine]
        description: >
          Eq. 16 in the recorded rounds - as written (literal; contracts at 0.94-0.98 per
          round) or with affine nuisance columns [1, x] (0.40-0.90 per round). The
          reported solution is the least-squares one either way.
        default: literal
      k_abs_tol_px:
        type: number
        minimum: 0
        description: In the stop rule, k1, k2 also count as settled when their change moves no edge by more.
        default: 0.05
      settle_tol_px:
        type: number
        exclusiveMinimum: 0
        description: Each Section 2.2 loop runs until no predicted u moves by more (its fixed point).
        default: 1.0e-4
      settle_max_rounds:
        type: integer
        minimum: 1
        description: Upper limit of rounds of a Section 2.2 loop.
        default: 2000
      min_edges:
        type: integer
        minimum: 5
        description: Fewer edges with a crossing give converged false and a message (4 unknowns + the noise).
        default: 6
      ls_tol_px:
        type: number
        exclusiveMinimum: 0
        description: Least squares reached when a Gauss-Newton step moves no edge's prediction by more.
        default: 1.0e-8
      ls_max_iterations:
        type: integer
        minimum: 1
        description: Gauss-Newton / Levenberg-Marquardt iterations before converged false.
        default: 50
      reject_sigma:
        type: number
        minimum: 0
        description: Edges whose residual exceeds this many robust sigmas (1.4826 x median |z|) are left out of the least squares and listed in paper.yaml (rejected_edges); 0 keeps every edge.
        default: 5.0
      reject_rounds:
        type: integer
        minimum: 0
        description: Rounds of rejection and refit, until the kept edges stay the same.
        default: 10
  benchmarks:
    type: object
    default: {}
    description: Benchmarks (targets benchmark_accuracy, benchmark_speed); never part of the default run.
    properties:
      accuracy:
        type: object
        default: {}
        additionalProperties: false
        description: >
          The accuracy benchmark (benchmarks.accuracy): the paper as published, the
          paper on sub-pixel edges and the mrcal fit on the same synthetic sessions, against
          the truth and the Cramer-Rao bound.
        properties:
          design:
            type: string
            enum: [star, full]
            description: >
              star - vary one factor at a time around the baseline (8 session scenarios per
              lens with the default levels); full - every combination (hours on 2 cores).
            default: star
          seeds: {type: integer, minimum: 2, default: 20, description: Observation-level sessions per session scenario.}
          rendered_seeds:
            type: integer
            minimum: 0
            default: 3
            description: >
              Sessions also rendered and run through the edge stage, per session scenario at
              the baseline noise and offset (every lens x stride).
          seed: {type: integer, default: 2017090622, description: Base seed of the benchmark sessions.}
          lenses:
            type: array
            items: {type: string}
            default: [06mm, 08mm, 16mm, 25mm, 35mm]
            description: Keys of simulation.catalog.
          noise_px:
            type: object
            additionalProperties: {type: number, minimum: 0}
            default: {low: 0.01, paper: 0.03, high: 0.1}
            description: >
              Sub-pixel edge noise levels, px (1 sigma); paper = what the edge stage measures
              on the simulator's replica of the paper's imaging (0.024-0.037 px).
          offsets_mm:
            type: array
            items: {type: number}
            default: [0.0, 5.0, 10.0]
            description: Projection centre in front of the pan axis (c_z), mm.
          strides:
            type: array
            items: {type: integer, minimum: 1}
            default: [1, 4, 8, 16]
            description: Sweep every n turntable steps.
          baseline:
            type: object
            default: {noise: paper, offset_mm: 0.0, stride: 4}
            additionalProperties: false
            properties:
              noise: {type: string}
              offset_mm: {type: number}
              stride: {type: integer, minimum: 1}
          fixed_pattern:
            type: object
            default: {}
            additionalProperties: false
            description: >
              The camera's fixed pattern: rendered sessions of the default camera with a PRNU
              shared by all of them and flat/dark captures, each session's edges extracted raw
              and flat-field corrected (linecal.flatfield); the baseline noise, offset and
              stride.
            properties:
              lenses:
                type: array
                items: {type: string}
                default: [08mm, 16mm]
                description: Keys of simulation.catalog ([] - no fixed-pattern scenarios).
              prnu_pct:
                type: array
                items: {type: number, exclusiveMinimum: 0}
                default: [0.5, 2.0]
                description: The camera's PRNU levels, 1-sigma percent.
              seeds: {type: integer, minimum: 2, default: 20, description: Rendered sessions per scenario.}
              stride: {type: integer, minimum: 1, description: Sweep stride (default the baseline's).}
              flat_field:
                type: object
                default: {flat_rows: 64, dark_rows: 64}
                description: The simulator's flat_field block of these sessions.
              dark_offset_e:
                type: number
                minimum: 0
                default: 100.0
                description: The camera's dark offset (simulation imaging.dark_offset_e).
          mount:
            type: object
            default: {}
            additionalProperties: false
            description: >
              Mounts: the sessions of one mount (one camera, lens and offset), one per board
              distance, each fitted on its own and all jointly (linefit.fit_mount, once it
              exists); the baseline noise and stride.
            properties:
              lenses:
                type: array
                items: {type: string}
                default: [16mm, 25mm, 35mm]
                description: Keys of simulation.catalog ([] - no mount scenarios).
              offsets_mm:
                type: array
                items: {type: number}
                default: [0.0, 5.0, 10.0]
                description: Projection centre in front of the pan axis (c_z), mm, unknown to the fits.
              distances_mm:
                type: array
                items: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1}
                default: [[1000, 1000], [1000, 2000]]
                description: >
                  Per distance set, the board distance of each session of a mount, mm: one
                  distance repeated (the same data without a second distance) or two.
              seeds: {type: integer, minimum: 2, default: 20, description: Observation-level mounts per scenario.}
              rendered_seeds: {type: integer, minimum: 0, default: 2, description: Rendered mounts per scenario.}
              stride: {type: integer, minimum: 1, description: Sweep stride (default the baseline's).}
          head:
            type: object
            default: {}
            additionalProperties: false
            description: >
              The head factor (benchmarks.design, kinds head and head_mount): sessions made on a
              pan_over_tilt head at the baseline noise, offset and stride, fitted with
              turntable.head stated (the cone model, its bound the extended model's) and
              without it (mrcal_no_head: the tilts logged, mrcal_fit unstated_head widen).
            properties:
              lenses:
                type: array
                items: {type: string}
                default: [06mm, 08mm, 16mm, 35mm]
                description: Keys of simulation.catalog ([] - no head scenarios).
              tilt_spans_deg:
                type: array
                items: {type: number, minimum: 0}
                default: [0.0, 2.0, 5.0]
                description: The levels, deg - the stripes' tilt readings evenly over +- each.
              angle_deg:
                type: number
                minimum: 0
                default: 0.5
                description: The tilt reading's zero, the camera's pitch and roll, each uniform in +- this per seed, deg.
              seeds: {type: integer, minimum: 2, default: 20, description: Observation-level sessions per scenario.}
              rendered_seeds: {type: integer, minimum: 0, default: 3, description: Rendered sessions per scenario.}
              mount:
                type: object
                default: {}
                additionalProperties: false
                description: Mounts on one pan_over_tilt head (its draws shared by the mount's sessions).
                properties:
                  lenses:
                    type: array
                    items: {type: string}
                    default: [16mm]
                    description: Keys of simulation.catalog ([] - no head mounts).
                  distances_mm:
                    type: array
                    items: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1}
                    default: [[1000, 2000]]
                    description: Per distance set, the board distance of each session of a mount, mm.
                  offset_mm: {type: number, default: 10.0, description: Projection centre in front of the pan axis (c_z), mm.}
                  tilt_span_deg: {type: number, minimum: 0, default: 5.0, description: The tilt readings over +- this, deg.}
                  seeds: {type: integer, minimum: 2, default: 20, description: Observation-level mounts per scenario.}
                  rendered_seeds: {type: integer, minimum: 0, default: 2, description: Rendered mounts per scenario.}
      speed:
        type: object
        default: {}
        additionalProperties: false
        description: >
          The speed benchmark (benchmarks.speed_benchmark): the default run against the
          floor (with and without the session figures, and with one job per stage), the per-job
          floor, a sessions series, one session per sensor preset. The defaults are the reduced
          configuration (11 min measured on 2 cores at load 1-2); the full one is sessions [1, 10, 50, 100], scale_stripes null, repeats 3,
          fit_strides [32, 16, 8, 4, 2, 1] (estimated at about an hour on 2 quiet cores).
        properties:
          sessions:
            type: array
            items: {type: integer, minimum: 1}
            minItems: 1
            default: [1, 10, 30]
            description: The sessions series, small sessions (sessions_lens, sessions_stripes).
          sessions_lens: {type: string, default: 06mm, description: Key of simulation.catalog.}
          sessions_stripes: {type: integer, minimum: 1, default: 2, description: Stripes of each series session.}
          scale:
            type: array
            items: {type: string}
            default: [2k-16mm, 4k-25mm, 8k-12mm, 16k-35mm]
            description: Sensor presets (keys of simulation.catalog), one session each.
          scale_stripes:
            type: [integer, "null"]
            minimum: 1
            default: 2
            description: >
              Stripes of each scale session (captures per stripe are the preset's own: 3000+
              on the 16k); null = simulation.board.stripes.
          repeats: {type: integer, minimum: 1, default: 2, description: Best of n for the floors and in-process timings.}
          noop_jobs: {type: integer, minimum: 2, default: 20, description: Jobs of the no-op Snakemake runs.}
          fit_strides:
            type: array
            items: {type: integer, minimum: 1}
            minItems: 1
            default: [16, 4, 1]
            description: The generalised fit on every n-th capture of one default session.
          edge_sessions: {type: integer, minimum: 1, default: 3, description: Default sessions timed in-process (one per lens).}
  simulation:
    type: object
    default: {}
    additionalProperties: false
    properties:
      seed:
        type: integer
        description: Base seed; each session's noise comes from (seed, lens key, session number).
        default: 20170913
      sessions_per_lens:
        type: integer
        minimum: 1
        description: Repeated calibrations per lens (the paper's Table 1 has six).
        default: 6
      folder:
        type: string
        pattern: "^[A-Za-z0-9._-]+$(?!\\n)"
        description: Sub-folder of data_dir that receives the synthetic sessions.
        default: synthetic
      lenses:
        type: array
        items: {type: string}
        description: Keys of `catalog` to simulate.
        default: [06mm, 08mm, 16mm]
      catalog:
        type: object
        description: Lenses the simulator can make, by key (folder name).
        default: {}
        additionalProperties:
          type: object
          additionalProperties: false
          required: [label, nominal_focal_length_mm, fx_px, u0_px, k1, k2, distance_mm]
          properties:
            label: {type: string, pattern: "^[A-Za-z0-9._-]+$(?!\\n)", description: Lens label in session.yaml.}
            nominal_focal_length_mm: {type: number, exclusiveMinimum: 0}
            fx_px: {type: number, exclusiveMinimum: 0, description: True focal length, px.}
            u0_px: {type: number, description: True principal point, px.}
            k1: {type: number}
            k2: {type: number}
            distance_mm: {type: number, exclusiveMinimum: 0, description: Pan axis to board.}
            sweep_stride_steps:
              type: integer
              minimum: 1
              description: Turntable steps between captures of a sweep.
              default: 4
            geometry: {type: object, description: Overrides of simulation.geometry for this lens.}
            turntable: {type: object, description: Overrides of simulation.turntable for this lens.}
            imaging: {type: object, description: Overrides of simulation.imaging for this lens.}
            board: {type: object, description: Overrides of simulation.board for this lens.}
            head:
              type: object
              additionalProperties: false
              required: [kind]
              description: >
                Revision 3: the turntable head these sessions are made with (linecal.simulate,
                head_view); absent, the paper's pan plane (the stripes reached at distance /
                cos(tilt)).
              properties:
                kind: {enum: [pan_over_tilt, tilt_over_pan]}
                tilt_span_deg: {type: number, minimum: 0, description: Logged tilts evenly over +- this.}
                tilt_offset_deg: {type: number, description: The tilt reading's zero error.}
                pitch_deg: {type: number, description: The camera's pitch on the platform.}
                roll_deg: {type: number, description: The camera's roll about its optical axis.}
                row_offset_px: {type: number, description: The sensor row's v - cy.}
                state_head: {type: boolean, description: Write turntable.head to session.yaml (default true).}
                state_row_offset: {type: boolean, description: Write sensor.row_offset_px (default false).}
            flat_field:
              $ref: "#/$defs/flat_field"
              description: Overrides of simulation.flat_field for this lens.
            sensor:
              type: object
              additionalProperties: false
              required: [pixels, pixel_pitch_um]
              description: >
                This lens on another camera than simulation.sensor, with its own fixed
                pattern (PRNU, seeded by camera_seed and the camera's name): entries
                naming the same camera share it.
              properties:
                pixels: {type: integer, minimum: 16, maximum: 65536, description: Samples per capture.}
                pixel_pitch_um: {type: number, exclusiveMinimum: 0}
                camera:
                  type: string
                  pattern: "^[A-Za-z0-9._-]+$(?!\\n)"
                  description: Camera name; default "<pixels>px-<pitch>um".
            mount:
              type: object
              additionalProperties: false
              required: [distances_mm]
              description: >
                Sessions of one mounting at several board distances (session.yaml
                mount.id "<lens key>-mNN"): sessions_per_mount consecutive session
                numbers form one mount, the distance cycling through distances_mm.
              properties:
                distances_mm:
                  type: array
                  items: {type: number, exclusiveMinimum: 0}
                  minItems: 1
                  description: Pan axis to board of the mount's sessions, in turn (replaces distance_mm).
                sessions_per_mount:
                  type: integer
                  minimum: 1
                  description: Sessions per mount; default one per distance.
                axis_offset_mm:
                  type: array
                  items: {type: number}
                  minItems: 2
                  maxItems: 2
                  description: >
                    True projection centre [x, z] in the pan head frame, mm (unknown to
                    the solvers); default simulation.geometry.axis_offset_mm.
                prior_sigma_mm:
                  description: >
                    Write a hand-measured prior into session.yaml: the truth plus a draw
                    of this 1-sigma (one per mount), mm, one value or [x, z]; default none.
                  oneOf:
                    - {type: number, exclusiveMinimum: 0}
                    - type: array
                      items: {type: number, exclusiveMinimum: 0}
                      minItems: 2
                      maxItems: 2
      camera_seed:
        type: integer
        description: >
          Seed of the default camera's fixed pattern (PRNU), shared by every lens on
          simulation.sensor; a catalog entry's sensor is its own camera.
        default: 3
      flat_field:
        $ref: "#/$defs/flat_field"
        description: Flat and dark captures of every synthetic session (default none).
      sensor:
        type: object
        default: {}
        additionalProperties: false
        properties:
          pixels: {type: integer, minimum: 16, default: 1436, description: Samples per capture.}
          pixel_pitch_um: {type: number, exclusiveMinimum: 0, default: 3.2, description: Pixel pitch.}
      turntable:
        type: object
        default: {}
        additionalProperties: false
        properties:
          step_deg: {type: number, exclusiveMinimum: 0, default: 0.0129, description: Pan step alpha.}
          accuracy_deg:
            type: number
            minimum: 0
            default: 0.0003
            description: 1-sigma random error of each pan position (also stated in session.yaml).
          periodic_amplitude_deg:
            type: number
            minimum: 0
            default: 0.0
            description: Amplitude of the gear train's periodic pan error.
          periodic_period_deg:
            type: number
            exclusiveMinimum: 0
            default: 4.0
            description: Period (in pan reading) of that error, e.g. one worm revolution.
          margin_deg:
            type: number
            minimum: 0
            default: 0.3
            description: Sweep beyond the outermost edge crossings.
      board:
        type: object
        default: {}
        additionalProperties: false
        properties:
          seed: {type: integer, default: 7, description: Seed of the printed board's layout.}
          stripes: {type: integer, minimum: 1, default: 10, description: Stripes swept per session.}
          stripe_height_mm: {type: number, exclusiveMinimum: 0, default: 5.0}
          segment_lengths_mm:
            type: array
            items: {type: number, exclusiveMinimum: 0}
            minItems: 1
            default: [10.0, 20.0, 30.0]
          same_layout:
            type: boolean
            description: >
              Print every stripe with one layout (sized for the entry's farthest distance)
              and state it in session.yaml as board.layout_mm; default false.
      geometry:
        type: object
        default: {}
        additionalProperties: false
        properties:
          distance_sigma_mm: {type: number, minimum: 0, default: 5.0, description: Session-to-session spread of the board distance.}
          board_yaw_deg: {type: number, default: 0.0, description: Systematic board yaw.}
          board_yaw_sigma_deg: {type: number, minimum: 0, default: 0.2, description: Residual yaw after the symmetry adjustment.}
          alignment_sigma_px: {type: number, minimum: 0, default: 0.3, description: Stripe centre off u_m at the reference pose.}
          axis_offset_mm:
            type: array
            items: {type: number}
            minItems: 2
            maxItems: 2
            default: [0.0, 0.0]
            description: Projection centre in the pan head frame (x sideways, z forward), mm; the paper assumes 0.
      imaging:
        type: object
        default: {}
        additionalProperties: false
        properties:
          blur_sigma_px: {type: number, minimum: 0, default: 0.9, description: Gaussian optical PSF.}
          white_level: {type: number, exclusiveMinimum: 0, default: 0.75, description: White at the image centre, fraction of full scale.}
          black_ratio: {type: number, minimum: 0, default: 0.06, description: Black reflectance over white.}
          vignetting_power: {type: number, minimum: 0, default: 4.0, description: cos^n vignetting.}
          illumination_slope: {type: number, minimum: 0, default: 0.05, description: 1-sigma linear light gradient along the board.}
          illumination_curvature: {type: number, minimum: 0, default: 0.08, description: Lamp hot spot (quadratic fall-off).}
          illumination_scale_mm: {type: number, exclusiveMinimum: 0, default: 500.0}
          flicker_pct: {type: number, minimum: 0, default: 0.3, description: Lamp flicker per capture, 1-sigma percent.}
          prnu_pct: {type: number, minimum: 0, default: 0.5, description: Photo-response non-uniformity, 1-sigma percent.}
          full_well_e: {type: number, exclusiveMinimum: 0, default: 10000.0}
          read_noise_e: {type: number, minimum: 0, default: 3.0}
          adc_bits: {type: integer, minimum: 1, maximum: 16, default: 8}
          png_bits: {type: integer, enum: [8, 16], default: 8}
          dark_offset_e:
            type: number
            minimum: 0
            description: Fixed dark offset of every sample (captures, flat, dark), electrons; default 0.
