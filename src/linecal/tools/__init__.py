"""Tools beside the workflow (issue 24): before, during and after a calibration.

- `handover`  a calibration as the machine that measures with the camera reads it:
              `load` (angle(u), pixel(angle), sigma_angle(u)), the pixel-to-angle
              table, the resampling look-up table, OpenCV FileStorage YAML, the
              intrinsics' covariance as JSON (`linecal-export`)
- `verify`    a new sweep predicted with the intrinsics held (`linecal-verify`), the
              projection difference of two calibrations (`linecal-diff`), a lens's
              history over its sessions' `captured` dates (drift)

docs/tools.md shows each in a few lines.
"""
