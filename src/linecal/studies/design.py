"""The accuracy benchmark's scenarios (no heavy imports: the Snakefile reads them).

[sc.name for sc in scenarios(config["benchmarks"]["accuracy"])]
# 06mm-paper-z0mm-x4: lens key, edge-noise level, offset c_z (mm), sweep stride (steps)
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class Scenario:
    lens: str
    noise: str
    offset_mm: float
    stride: int

    @property
    def name(self) -> str:
        return f"{self.lens}-{self.noise}-z{self.offset_mm:g}mm-x{self.stride}"


def scenarios(bench: Mapping) -> list[Scenario]:
    """The design of `bench` (config benchmarks.accuracy): `star` varies one factor
    at a time around the baseline, `full` crosses every level of every factor."""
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


def is_baseline(sc: Scenario, bench: Mapping) -> bool:
    base = bench["baseline"]
    return (sc.noise, sc.offset_mm, sc.stride) == (
        base["noise"],
        float(base["offset_mm"]),
        int(base["stride"]),
    )
