"""Align the board from one capture row (Section 3.2): stripe centre against u_m, board
yaw, exposure and focus, each with what to adjust.

    linecal-align data/lab/s01/session.yaml --png row.png            # a 1-row PNG
    linecal-align data/lab/s01/session.yaml --png captures.png --row 0
    linecal-align SESSION_YAML --watch live.raw --bits 12 --calibration results/sessions/lab/s00
    linecal-align SESSION_YAML --watch live.png --interval 0.5

The row: a row of a PNG (--row, default its last: the newest capture), or with
--watch the newest complete row of a growing capture file (PNG, re-read when it
changes and decodes; or .raw: little-endian samples, sensor.pixels a row, 8 or
16 bits per --bits) printed again at each change until Ctrl-C. With
--calibration (a calibration.yaml or its folder) the rays are the lens's own,
else the nominal pinhole (distortion then biases the yaw and the pan). Exit 0
when aligned, exposed and focused, 3 when something is to adjust (one row).
"""

from __future__ import annotations

import time
from pathlib import Path

from linecal.cli import parser
from linecal.workflow.stage import guard, start

ADJUST_STATUS = 3


def main(argv=None) -> int:
    p = parser("linecal-align", __doc__)
    p.add_argument("session_yaml", type=Path, help="the session's session.yaml")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--png", type=Path, help="a PNG of capture rows")
    src.add_argument("--watch", type=Path, help="a growing capture file (PNG or .raw)")
    p.add_argument("--row", type=int, default=-1, help="the PNG's row (default: its last)")
    p.add_argument("--bits", type=int, default=8, help="bits per .raw sample (8 or 16)")
    p.add_argument("--calibration", type=Path, help="calibration.yaml or its folder")
    p.add_argument("--interval", type=float, default=1.0, help="--watch: seconds between looks")
    p.add_argument("--max-updates", type=int, default=0, help="--watch: stop after N (0: never)")
    a = p.parse_args(argv)

    def go():
        import cv2

        from linecal import session
        from linecal.errors import LinecalError
        from linecal.tools import align, handover

        meta = session.read_session_meta(a.session_yaml)
        cal = handover.load(a.calibration) if a.calibration else None
        pixels = int(meta["sensor"]["pixels"])
        if a.png:
            img = cv2.imread(str(a.png), cv2.IMREAD_UNCHANGED)
            if img is None or img.ndim != 2:
                raise LinecalError(a.png, "not a grayscale PNG", "pass the camera's rows as PNG")
            result = align.align_row(img[a.row], meta, cal)
            print(result.summary())
            return 0 if result.aligned else ADJUST_STATUS
        seen, updates = None, 0
        try:
            while True:
                stamp = a.watch.stat() if a.watch.exists() else None
                key = None if stamp is None else (stamp.st_mtime_ns, stamp.st_size)
                if key is not None and key != seen:
                    row = align.newest_row(a.watch, pixels, a.bits)
                    if row is not None:
                        seen = key
                        print(time.strftime("%H:%M:%S"), align.align_row(row, meta, cal).summary())
                        updates += 1
                        if a.max_updates and updates >= a.max_updates:
                            return 0
                time.sleep(a.interval)
        except KeyboardInterrupt:
            return 0

    start(p.prog)
    return guard(go, p.prog)
