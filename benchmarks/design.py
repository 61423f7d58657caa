"""The accuracy benchmark's scenarios (no heavy imports: the Snakefile reads them).

[sc.name for sc in scenarios(config["benchmarks"]["accuracy"])]
# 06mm-paper-z0mm-x4                 a session scenario: lens, edge noise, offset c_z (mm), stride
# 16mm-paper-z0mm-x4-prnu2pct        fixed pattern: the camera's PRNU (%), raw and flat-corrected
# 35mm-paper-z5mm-x4-mount1000+2000  a mount: one session per board distance (mm)

Three kinds of scenario:

- `session`: one session per seed, observation-level (`seeds`), and rendered
  through the edge stage (`rendered_seeds`) wherever noise and offset are the
  baseline's, so that every lens x stride gets rendered sessions;
- `fixed_pattern`: rendered only: the default camera with a PRNU of `prnu_pct`
  (one pattern for every session of the camera) and flat/dark captures, each
  session's edges extracted raw and flat-field corrected;
- `mount`: one mount per seed, a session at each of `distances_mm` (one
  distance repeated, or two), the projection centre `offset_mm` in front of the
  pan axis, every session fitted on its own and the mount jointly.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass

KINDS = ("session", "fixed_pattern", "mount")


@dataclass(frozen=True)
class Scenario:
    lens: str
    noise: str
    offset_mm: float
    stride: int
    kind: str = "session"
    prnu_pct: float | None = None  # fixed_pattern: the camera's PRNU, 1-sigma %
    distances_mm: tuple[float, ...] = ()  # mount: the board distance of each session

    @property
    def name(self) -> str:
        base = f"{self.lens}-{self.noise}-z{self.offset_mm:g}mm-x{self.stride}"
        if self.kind == "fixed_pattern":
            return f"{base}-prnu{self.prnu_pct:g}pct"
        if self.kind == "mount":
            return f"{base}-mount{'+'.join(f'{d:g}' for d in self.distances_mm)}"
        return base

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


def scenarios(bench: Mapping) -> list[Scenario]:
    """Every scenario of `bench` (config benchmarks.accuracy), session ones first."""
    return [*session_scenarios(bench), *fixed_pattern_scenarios(bench), *mount_scenarios(bench)]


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
    if sc.kind == "mount":
        n_obs, n_rendered = int(bench["mount"]["seeds"]), int(bench["mount"]["rendered_seeds"])
    else:
        n_obs = int(bench["seeds"])
        n_rendered = int(bench["rendered_seeds"]) if is_rendered_cell(sc, bench) else 0
    return [(s, False) for s in range(1, n_obs + 1)] + [(s, True) for s in range(1, n_rendered + 1)]
