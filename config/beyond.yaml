# Beyond the paper's limit (Section 3.3): 25 and 35 mm lenses on the paper's
# 0.0129 deg turntable, with what the paper assumes away: the projection
# centre 5 mm in front of the pan axis, the board yawed 1 deg, and a periodic
# gear error of the turntable. Run it into its own folders:
#
#   .venv/bin/snakemake --cores 2 --keep-going --configfile config/config.yaml config/beyond.yaml
#
data_dir: data-beyond
results_dir: results-beyond
simulation:
  sessions_per_lens: 3
  lenses: [06mm, 16mm, 25mm, 35mm]
  geometry:
    axis_offset_mm: [0.0, 5.0]
    board_yaw_deg: 1.0
  turntable:
    periodic_amplitude_deg: 0.002
    periodic_period_deg: 4.0
mrcal_fit:
  turntable_periods_deg: [4.0]
