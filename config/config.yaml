# linecal workflow configuration. Validated against src/linecal/schemas/config.schema.yaml,
# which documents every key and its default. Override on the command line,
# e.g. `snakemake --cores 2 --config data_dir=/lab/sessions simulate=false`.

# Root below which every folder holding a session.yaml is one session. The tables
# always describe the sessions under this root; one results folder per data root.
data_dir: data

# Run only these sessions (shell-style patterns of session paths below data_dir,
# e.g. `--config 'sessions=lab/*'`); the others are left as they are and the tables
# are rebuilt from every session with a current result. null = every session.
sessions: null

# Generate the built-in synthetic sessions (data/synthetic/...) before solving.
simulate: true

# How a session's stages run: "one" job per session (rule session: edges, both
# methods, calibration and certificate in one process, each stage still a file-based
# step with its own log, provenance and failure record) or one job per stage
# ("stages": rules extract_edges, solve_paper, fit_mrcal, calibration, certificate).
session_jobs: one

# Draw each session's four figures in every run (results/figures/sessions/...), one
# job per lens folder. Off: `snakemake --cores 2 figures` draws them when asked.
session_figures: true

# Fork a local run's session and figure jobs from one process that has imported their
# libraries and loaded numba's kernels once (linecal.workflow.warm): the same results,
# less start-up CPU per job. Local runs only (a cluster's jobs start on their own).
warm_jobs: true

# Session path (relative to data_dir) whose iteration histories make Tables 2-3;
# null = the first built-in synthetic session whose paper solve converged.
iteration_tables_session: null

# Which edges feed the paper's solver: "subpixel" (linecal: sub-pixel edges,
# crossings interpolated between captures) or "pixel" (the paper as published:
# pixel-level edges, crossing at the nearest capture).
paper_edges: subpixel

# Edge extraction settings; every key and its default: `edges` in the schema.
edges: {}

# The generalised mrcal line-projection fit: LENSMODEL_OPENCV4 on the line, the
# projection centre's offset from the pan axis estimated where the data allow.
# Every key and its default: `mrcal_fit` in the schema.
mrcal_fit:
  lensmodel: LENSMODEL_OPENCV4
  turntable_periods_deg: []
  # tilts logged per stripe, no turntable.head stated: warn and widen the answer of
  # record by the bias a pan_over_tilt head would leave (warn: the warning only)
  unstated_head: widen
  # systematic_pan_estimate: true fits the smooth turntable error's Legendre amplitudes
  # (P1..P`systematic_pan_shapes`, prior N(0, accuracy_deg)) instead of allowing for them
  # in the stated sigmas; false keeps the allowance; auto (the schema's default): true
  # where session.yaml states turntable.head: pan_over_tilt, false elsewhere

# The paper's model solved by least squares, from its Section 2.2/2.4 rounds (10 on
# record for Tables 2-3; the 0.5 % / 15-round stop rule reported, not decisive).
# Every key and its default: `paper_solver` in the schema.
paper_solver: {}

# Benchmarks: `snakemake --cores 2 benchmark_accuracy` (about 65 CPU-minutes with
# these settings, half an hour or more on 2 free cores; 6 and 8 mm every step cost
# most) and `snakemake --cores 2 benchmark_speed` (11 min measured at load 1-2);
# results in results/benchmarks/.
benchmarks:
  accuracy:
    design: star          # one factor at a time around the baseline; full: every combination
    seeds: 20
    rendered_seeds: 3     # per lens x stride (baseline noise, offset), through the edge stage
    lenses: [06mm, 08mm, 16mm, 25mm, 35mm]
    noise_px: {low: 0.01, paper: 0.03, high: 0.1}
    offsets_mm: [0.0, 5.0, 10.0]
    strides: [1, 4, 8, 16]
    baseline: {noise: paper, offset_mm: 0.0, stride: 4}
    # the camera's fixed pattern (PRNU), one for all its sessions; rendered with
    # flat/dark captures, every session's edges extracted raw and flat-field corrected
    fixed_pattern:
      lenses: [08mm, 16mm]
      prnu_pct: [0.5, 2.0]
      seeds: 20
    # mounts: one session per board distance, fitted one by one and jointly
    mount:
      lenses: [16mm, 25mm, 35mm]
      offsets_mm: [0.0, 5.0, 10.0]
      distances_mm: [[1000, 1000], [1000, 2000]]   # one distance (twice) vs two
      seeds: 20
      rendered_seeds: 2
    # the head factor: sessions on a pan_over_tilt head (tilts logged over +- each span,
    # the reading's zero, the camera's pitch and roll within +-angle_deg), fitted with
    # and without turntable.head; and mounts on one such head
    head:
      lenses: [06mm, 08mm, 16mm, 35mm]
      tilt_spans_deg: [0.0, 2.0, 5.0]
      angle_deg: 0.5
      seeds: 20
      rendered_seeds: 3
      mount: {lenses: [16mm], distances_mm: [[1000, 2000]], offset_mm: 10.0,
              tilt_span_deg: 5.0, seeds: 20, rendered_seeds: 2}
  # The reduced configuration (measured: 11 min on 2 cores at load 1-2, see
  # docs/benchmarks/speed.md); the full one: sessions [1, 10, 50, 100],
  # scale_stripes null, repeats 3, fit_strides [32, 16, 8, 4, 2, 1] (estimated
  # at about an hour on 2 quiet cores; not measured).
  speed:
    sessions: [1, 10, 30]   # small sessions: sessions_lens, sessions_stripes stripes each
    sessions_lens: 06mm
    sessions_stripes: 2
    scale: [2k-16mm, 4k-25mm, 8k-12mm, 16k-35mm]   # one session each
    scale_stripes: 2        # captures per stripe the preset's own (16k: 3000+); null: 10
    repeats: 2
    noop_jobs: 20
    fit_strides: [16, 4, 1]
    edge_sessions: 3

simulation:
  seed: 20170913
  sessions_per_lens: 6
  folder: synthetic     # sessions go to <data_dir>/<folder>/<lens key>/sNN
  lenses: [06mm, 08mm, 16mm]
  # The lenses the simulator can make; `lenses` above picks which. fx, u0, k1,
  # k2 are the means of the paper's Table 1 (6, 8, 16 mm); 25 and 35 mm go past
  # the paper's Section 3.3 limit (fx = focal length / pixel pitch).
  catalog:
    06mm: {label: 6mm, nominal_focal_length_mm: 6, fx_px: 1653.6, u0_px: 801.0,
           k1: -0.0983, k2: 0.2418, distance_mm: 600, sweep_stride_steps: 4}
    08mm: {label: 8mm, nominal_focal_length_mm: 8, fx_px: 2107.8, u0_px: 838.6,
           k1: -0.1004, k2: 0.5905, distance_mm: 700, sweep_stride_steps: 4}
    16mm: {label: 16mm, nominal_focal_length_mm: 16, fx_px: 4211.4, u0_px: 985.6,
           k1: -0.0072, k2: 0.0804, distance_mm: 1000, sweep_stride_steps: 2}
    25mm: {label: 25mm, nominal_focal_length_mm: 25, fx_px: 7812.5, u0_px: 760.0,
           k1: -0.05, k2: 0.0, distance_mm: 1500, sweep_stride_steps: 1}
    35mm: {label: 35mm, nominal_focal_length_mm: 35, fx_px: 10937.5, u0_px: 690.0,
           k1: 0.03, k2: 0.0, distance_mm: 2000, sweep_stride_steps: 1}
    # Data contract revision 2. Mounts: sessions 1, 2 are mount <key>-m01 at 1 and
    # 2 m, sessions 3, 4 mount -m02, ...; the projection centre 10 mm in front of
    # the pan axis, unknown to the solvers (35mm-mount also states a hand-measured
    # prior of 3 mm sigma); every stripe printed alike and stated (board.layout_mm).
    16mm-mount: {label: 16mm-mount, nominal_focal_length_mm: 16, fx_px: 4211.4, u0_px: 985.6,
                 k1: -0.0072, k2: 0.0804, distance_mm: 1000, sweep_stride_steps: 2,
                 mount: {distances_mm: [1000, 2000], axis_offset_mm: [0.0, 10.0]},
                 board: {same_layout: true}}
    35mm-mount: {label: 35mm-mount, nominal_focal_length_mm: 35, fx_px: 10937.5, u0_px: 690.0,
                 k1: 0.03, k2: 0.0, distance_mm: 1000, sweep_stride_steps: 1,
                 mount: {distances_mm: [1000, 2000], axis_offset_mm: [0.0, 10.0],
                         prior_sigma_mm: 3.0},
                 board: {same_layout: true}}
    # Flat-field: the default camera with a 2 % PRNU and a dark offset of 100 e-,
    # with 64 rows of flat.png and of dark.png per session.
    08mm-flat: {label: 8mm-flat, nominal_focal_length_mm: 8, fx_px: 2107.8, u0_px: 838.6,
                k1: -0.1004, k2: 0.5905, distance_mm: 700, sweep_stride_steps: 4,
                imaging: {prnu_pct: 2.0, dark_offset_e: 100.0},
                flat_field: {flat_rows: 64, dark_rows: 64}}
    16mm-flat: {label: 16mm-flat, nominal_focal_length_mm: 16, fx_px: 4211.4, u0_px: 985.6,
                k1: -0.0072, k2: 0.0804, distance_mm: 1000, sweep_stride_steps: 2,
                imaging: {prnu_pct: 2.0, dark_offset_e: 100.0},
                flat_field: {flat_rows: 64, dark_rows: 64}}
    # Sensor presets (issue 15), each its own camera. beta = pitch / focal length
    # against the turntable step alpha = 0.0129 deg (Section 3.3), like the paper's
    # lenses from well inside the range to beyond it: 2k 16 mm 1.94 alpha, 4k 25 mm
    # 1.24, 8k 12 mm 1.30 (at the limit in field of view per pixel, 0.95), 16k
    # 35 mm 0.44 (beyond it, as 35mm above; 3000+ captures per stripe at stride 2).
    # The 8k's wide lens falls off as cos^2 (a retrofocus design), its lamps light
    # a wider board.
    2k-16mm: {label: 2k-16mm, nominal_focal_length_mm: 16, fx_px: 2285.7, u0_px: 1036.0,
              k1: -0.05, k2: 0.02, distance_mm: 800, sweep_stride_steps: 4,
              sensor: {pixels: 2048, pixel_pitch_um: 7.0, camera: 2k7um}}
    4k-25mm: {label: 4k-25mm, nominal_focal_length_mm: 25, fx_px: 3571.4, u0_px: 2062.0,
              k1: -0.03, k2: 0.0, distance_mm: 1000, sweep_stride_steps: 4,
              sensor: {pixels: 4096, pixel_pitch_um: 7.0, camera: 4k7um}}
    8k-12mm: {label: 8k-12mm, nominal_focal_length_mm: 12, fx_px: 3428.6, u0_px: 4110.0,
              k1: -0.02, k2: 0.0, distance_mm: 800, sweep_stride_steps: 4,
              sensor: {pixels: 8192, pixel_pitch_um: 3.5, camera: 8k3.5um},
              imaging: {vignetting_power: 2.0, illumination_scale_mm: 1500.0}}
    16k-35mm: {label: 16k-35mm, nominal_focal_length_mm: 35, fx_px: 10000.0, u0_px: 8205.0,
               k1: -0.01, k2: 0.0, distance_mm: 1000, sweep_stride_steps: 2,
               sensor: {pixels: 16384, pixel_pitch_um: 3.5, camera: 16k3.5um}}
