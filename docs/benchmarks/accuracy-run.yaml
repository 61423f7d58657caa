# The configuration of the measured run in docs/benchmarks/accuracy.md, over
# config/config.yaml:
#   nice -n 10 snakemake --cores 2 --configfile docs/benchmarks/accuracy-run.yaml benchmark_accuracy
# Sized to about 45 CPU-minutes: every lens x stride rendered (16 seeds), the star's
# noise levels, no offsets beyond 0 (offsets_mm replaces the list; noise_px is a
# mapping and merges), one fixed-pattern level, one mount scenario (the mount fit
# does not exist yet: its joint row says so).
benchmarks:
  accuracy:
    design: star
    seeds: 2
    rendered_seeds: 16   # docs/benchmarks/accuracy.md; an earlier run with 8 gave the same picture
    lenses: [06mm, 08mm, 16mm, 25mm, 35mm]
    offsets_mm: [0.0]
    strides: [1, 4, 8, 16]
    baseline: {noise: paper, offset_mm: 0.0, stride: 4}
    fixed_pattern:
      lenses: [08mm, 16mm]
      prnu_pct: [2.0]
      seeds: 8
    mount:
      lenses: [16mm]
      offsets_mm: [10.0]
      distances_mm: [[1000, 2000]]
      seeds: 2
      rendered_seeds: 0
