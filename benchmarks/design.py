"""The accuracy benchmark's scenarios (no heavy imports: the Snakefile reads them).

[sc.name for sc in scenarios(config["benchmarks"]["accuracy"])]
# 06mm-paper-z0mm-x4                 a session scenario: lens, edge noise, offset c_z (mm), stride
# 16mm-paper-z0mm-x4-prnu2pct        fixed pattern: the camera's PRNU (%), raw and flat-corrected
# 35mm-paper-z5mm-x4-mount1000+2000  a mount: one session per board distance (mm)
# 08mm-paper-z0mm-x4-pot5deg         a pan-over-tilt head, tilts logged over +-5 deg
# 16mm-paper-z10mm-x4-mount1000+2000-pot5deg  a mount on a pan-over-tilt head

Five kinds of scenario:

- `session`: one session per seed, observation-level (`seeds`), and rendered
  through the edge stage (`rendered_seeds`) wherever noise and offset are the
  baseline's, so that every lens x stride gets rendered sessions;
- `fixed_pattern`: rendered only: the default camera with a PRNU of `prnu_pct`
  (one pattern for every session of the camera) and flat/dark captures, each
  session's edges extracted raw and flat-field corrected;
- `mount`: one mount per seed, a session at each of `distances_mm` (one
  distance repeated, or two), the projection centre `offset_mm` in front of the
  pan axis, every session fitted on its own and the mount jointly;
- `head`: the head factor, one level per `head.tilt_spans_deg` at the baseline
  (observation-level and rendered seeds, `head.seeds`, `head.rendered_seeds`): the
  sessions made on a pan_over_tilt head (`linecal.simulate`'s `head`), the tilt
  readings evenly over +-tilt_span_deg, the reading's zero, the camera's pitch and
  roll drawn per seed within +-`head.angle_deg`; the fit with the head stated and,
  on the same sessions, without it (`benchmarks.methods`, "mrcal_no_head");
- `head_mount`: a mount (as `mount`) whose sessions share one such head
  (`head.mount`).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass

KINDS = ("session", "fixed_pattern", "mount", "head", "head_mount")
MOUNT_KINDS = ("mount", "head_mount")  # a seed is one mount: a session per board distance
HEAD_KINDS = ("head", "head_mount")  # made on a pan_over_tilt head (`head_spec`)
HEAD_KIND = "pan_over_tilt"  # the head of the head factor
HEAD_STREAM = 22  # the head's draws (`head_spec`): a stream of their own


@dataclass(frozen=True)
class Scenario:
    lens: str
    noise: str
    offset_mm: float
    stride: int
    kind: str = "session"
    prnu_pct: float | None = None  # fixed_pattern: the camera's PRNU, 1-sigma %
    distances_mm: tuple[float, ...] = ()  # mount: the board distance of each session
    tilt_span_deg: float | None = None  # head kinds: the logged tilts span +- this

    @property
    def name(self) -> str:
        base = f"{self.lens}-{self.noise}-z{self.offset_mm:g}mm-x{self.stride}"
        if self.kind == "fixed_pattern":
            return f"{base}-prnu{self.prnu_pct:g}pct"
        if self.is_mount:
            base = f"{base}-mount{'+'.join(f'{d:g}' for d in self.distances_mm)}"
        if self.kind in HEAD_KINDS:
            return f"{base}-pot{self.tilt_span_deg:g}deg"
        return base

    @property
    def is_mount(self) -> bool:
        return self.kind in MOUNT_KINDS

    @property
    def board_mm(self) -> str:
        """The board distances of a mount, "1000+2000" ("" for the other kinds)."""
        return "+".join(f"{d:g}" for d in self.distances_mm)


def session_scenarios(bench: Mapping) -> list[Scenario]:
    """The session design of `bench`: `star` varies one factor at a time around the
    baseline, `full` crosses every level of every factor."""
    base = bench["baseline"]
    lenses, noises = list(bench["lenses"]), list(bench["noise_px"])
    offsets, strides = [float(v) for v in bench["offsets_mm"]], [int(v) for v in bench["strides"]]
    if bench["design"] == "full":
        grid = itertools.product(lenses, noises, offsets, strides)
        return [Scenario(*g) for g in grid]
    out = []
    for lens in lenses:
        b = Scenario(lens, base["noise"], float(base["offset_mm"]), int(base["stride"]))
        out.append(b)
        out += [Scenario(lens, n, b.offset_mm, b.stride) for n in noises if n != b.noise]
        out += [Scenario(lens, b.noise, o, b.stride) for o in offsets if o != b.offset_mm]
        out += [Scenario(lens, b.noise, b.offset_mm, s) for s in strides if s != b.stride]
    return out


def fixed_pattern_scenarios(bench: Mapping) -> list[Scenario]:
    """One per lens and PRNU level of `bench["fixed_pattern"]`, at the baseline."""
    fp, base = bench["fixed_pattern"], bench["baseline"]
    stride = int(fp.get("stride") or base["stride"])
    return [
        Scenario(lens, base["noise"], float(base["offset_mm"]), stride, "fixed_pattern", float(p))
        for lens in fp["lenses"]
        for p in fp["prnu_pct"]
    ]


def mount_scenarios(bench: Mapping) -> list[Scenario]:
    """One per lens, offset and distance set of `bench["mount"]`."""
    m, base = bench["mount"], bench["baseline"]
    stride = int(m.get("stride") or base["stride"])
    return [
        Scenario(lens, base["noise"], float(o), stride, "mount", None, tuple(map(float, ds)))
        for lens in m["lenses"]
        for o in m["offsets_mm"]
        for ds in m["distances_mm"]
    ]


def head_scenarios(bench: Mapping) -> list[Scenario]:
    """The head factor (`bench["head"]`): per lens, one scenario per tilt span at the
    baseline noise, offset and stride (in either design: one factor at a time); then one
    head mount per lens and distance set of `head.mount`, at its offset and tilt span."""
    h, base = bench["head"], bench["baseline"]
    noise, offset, stride = base["noise"], float(base["offset_mm"]), int(base["stride"])
    out = [
        Scenario(lens, noise, offset, stride, "head", tilt_span_deg=float(span))
        for lens in h["lenses"]
        for span in h["tilt_spans_deg"]
    ]
    m = h["mount"]
    out += [
        Scenario(
            lens,
            noise,
            float(m["offset_mm"]),
            stride,
            "head_mount",
            None,
            tuple(map(float, ds)),
            float(m["tilt_span_deg"]),
        )
        for lens in m["lenses"]
        for ds in m["distances_mm"]
    ]
    return out


def head_spec(sc: Scenario, bench: Mapping, seed: int) -> dict | None:
    """spec["head"] (`linecal.simulate`) of seed `seed` of a head scenario, else None:
    the tilt readings over +-tilt_span_deg, the reading's zero, the camera's pitch and
    roll each uniform in +-`head.angle_deg`, from the seed's own stream (the same for
    every session of a mount and every tilt span of a lens: only the span differs)."""
    if sc.kind not in HEAD_KINDS:
        return None
    import numpy as np  # only where a session is made (the Snakefile reads this module)

    angle = float(bench["head"]["angle_deg"])
    rng = np.random.default_rng([int(bench["seed"]), seed, HEAD_STREAM])
    zero, pitch, roll = (float(v) for v in rng.uniform(-angle, angle, 3))
    return {
        "kind": HEAD_KIND,
        "tilt_span_deg": float(sc.tilt_span_deg),
        "tilt_offset_deg": zero,
        "pitch_deg": pitch,
        "roll_deg": roll,
    }


def scenarios(bench: Mapping) -> list[Scenario]:
    """Every scenario of `bench` (config benchmarks.accuracy), session ones first."""
    return [
        *session_scenarios(bench),
        *fixed_pattern_scenarios(bench),
        *mount_scenarios(bench),
        *head_scenarios(bench),
    ]


def is_baseline(sc: Scenario, bench: Mapping) -> bool:
    """A session scenario at the baseline noise, offset and stride."""
    return is_rendered_cell(sc, bench) and sc.stride == int(bench["baseline"]["stride"])


def is_rendered_cell(sc: Scenario, bench: Mapping) -> bool:
    """A session scenario at the baseline noise and offset (any stride): its seeds are
    also rendered and run through the edge stage (every lens x stride)."""
    base = bench["baseline"]
    return sc.kind == "session" and (sc.noise, sc.offset_mm) == (
        base["noise"],
        float(base["offset_mm"]),
    )


def seed_plan(sc: Scenario, bench: Mapping) -> list[tuple[int, bool]]:
    """(seed, rendered) of every seed `sc` runs: observation-level seeds first."""
    if sc.kind == "fixed_pattern":
        return [(s, True) for s in range(1, int(bench["fixed_pattern"]["seeds"]) + 1)]
    blocks = {"mount": bench["mount"], "head": bench["head"], "head_mount": bench["head"]["mount"]}
    if sc.kind in blocks:
        n_obs, n_rendered = (int(blocks[sc.kind][k]) for k in ("seeds", "rendered_seeds"))
    else:
        n_obs = int(bench["seeds"])
        n_rendered = int(bench["rendered_seeds"]) if is_rendered_cell(sc, bench) else 0
    return [(s, False) for s in range(1, n_obs + 1)] + [(s, True) for s in range(1, n_rendered + 1)]
