# linecal workflow configuration. Validated against src/linecal/schemas/config.schema.yaml,
# which documents every key and its default. Override on the command line,
# e.g. `snakemake --cores 2 --config data_dir=/lab/sessions simulate=false`.

# Root below which every folder holding a session.yaml is one session.
data_dir: data

# Generate the built-in synthetic sessions (data/synthetic/...) before solving.
simulate: true

# Session path (relative to data_dir) whose iteration histories make Tables 2-3;
# null = the first session in sorted order.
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

# The paper's solver: its stop rule (0.5 %), 15 rounds at most, 10 rounds on
# record for Tables 2-3, eq. 16 with affine nuisance columns. Every key and its
# default: `paper_solver` in the schema.
paper_solver: {}

# Benchmarks: `snakemake --cores 2 benchmark_accuracy` (about 25 min on 2 cores
# with these settings) and `benchmark_speed`; results in results/benchmarks/.
benchmarks:
  accuracy:
    design: star          # one factor at a time around the baseline; full: every combination
    seeds: 20
    rendered_seeds: 4     # baseline sessions also rendered and run through the edge stage
    lenses: [06mm, 08mm, 16mm, 25mm, 35mm]
    noise_px: {low: 0.01, paper: 0.03, high: 0.1}
    offsets_mm: [0.0, 5.0, 10.0]
    strides: [1, 4, 16]
    baseline: {noise: paper, offset_mm: 0.0, stride: 4}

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
