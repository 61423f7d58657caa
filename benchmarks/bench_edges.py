"""Throughput and memory of edge extraction (linecal.edges.extract_session), one core.

    OPENBLAS_NUM_THREADS=1 taskset -c 0 python -m benchmarks.bench_edges speed [--repeats 5]
    python -m benchmarks.bench_edges memory --pixels 16384 --captures 3000 --stripes 10

Not a test (pytest does not collect it): it prints measured figures.

speed: simulated sessions of two sensors, rendered once and cached under
--cache (PNG samples, as the stage gets them): "default" (the config's 6 mm
session, 1436 px) and "8192px" (8192 px x 3.5 um, a 25 mm lens, the same board
segments 10/20/30 mm). Mpx/s = pixels x captures / seconds, the best of N
repeats, in wall time and in the process's CPU time (the machine is shared:
CPU time is what one core spends); plus the first call (JIT caches loaded or
compiled) in a new process.

memory: a large session of sweeps (analytic u(pan), rendered in blocks and
exposed to 12-bit samples in uint16; first run: makes and caches it), then
extract_session on it; prints ru_maxrss of the process before and after
extraction, and the image's size. Run it under /usr/bin/time -v.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from linecal import edges, render, simulate
from linecal.config import load_config

ROOT = Path(__file__).resolve().parents[1]

SENSORS = {
    "default": {"lens": "06mm", "overrides": {}},
    "8192px": {
        "lens": "25mm",
        "overrides": {
            "sensor": {"pixels": 8192, "pixel_pitch_um": 3.5},
            "lens": {
                "nominal_focal_length_mm": 25,
                "fx_px": 7200.0,
                "u0_px": 4150.0,
                "k1": -0.03,
                "k2": 0.0,
            },
            "geometry": {"distance_mm": 1000.0},
            "turntable": {"sweep_stride_steps": 4},
        },
    },
}


def make_session(name: str, cache: Path):
    """(image, stripe, pan_deg, reference_row, u_m_px, fx_guess_px) of sensor `name`."""
    path = cache / f"bench_edges_{name}.npz"
    if path.exists():
        z = np.load(path)
        ref = dict(zip(z["ref_stripe"].tolist(), z["ref_row"].tolist(), strict=True))
        return z["image"], z["stripe"], z["pan_deg"], ref, float(z["u_m"]), float(z["fx_guess"])
    cfg = load_config(ROOT / "config" / "config.yaml")
    spec, seeds = simulate.session_spec(cfg["simulation"], SENSORS[name]["lens"], 1)
    for block, values in SENSORS[name]["overrides"].items():
        spec[block] = {**spec[block], **values}
    sim = simulate.simulate_session(spec, seeds)
    t = sim.turntable
    refs = np.flatnonzero(t["reference"] == 1)
    sensor = sim.meta["sensor"]
    u_m = (int(sensor["pixels"]) - 1) / 2
    fx_guess = sim.meta["nominal_focal_length_mm"] * 1000 / sensor["pixel_pitch_um"]
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        image=sim.image,
        stripe=t["stripe"],
        pan_deg=t["pan_deg"],
        ref_stripe=t["stripe"][refs],
        ref_row=refs,
        u_m=u_m,
        fx_guess=fx_guess,
    )
    return make_session(name, cache)


def run_extract(args):
    image, stripe, pan, ref, u_m, fx_guess = args
    return edges.extract_session(image, stripe, pan, ref, u_m, fx_guess, edges.EdgeSettings())


def speed(a) -> None:
    for name in a.sensors:
        args = make_session(name, a.cache)
        image = args[0]
        mpx = image.size / 1e6
        times, cpu = [], []
        for _ in range(a.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            edge_table, obs = run_extract(args)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        best = min(times)
        n_rows = image.shape[0]
        print(
            f"{name}: {n_rows} captures x {image.shape[1]} px = {mpx:.2f} Mpx, "
            f"{len(obs['row'])} observations ({len(obs['row']) / n_rows:.1f} per capture), "
            f"{len(edge_table['edge'])} edges; best of {a.repeats}: {best:.3f} s = "
            f"{mpx / best:.1f} Mpx/s (median {np.median(times):.3f} s); CPU time, best: "
            f"{min(cpu):.3f} s = {mpx / min(cpu):.1f} Mpx/s"
        )
        if a.first_call:
            code = (
                "import sys, time; sys.argv = ['x']; t0 = time.perf_counter();"
                "import bench_edges as b; from pathlib import Path;"
                f"args = b.make_session({name!r}, Path({str(a.cache)!r}));"
                "t1 = time.perf_counter(); b.run_extract(args); t2 = time.perf_counter();"
                "print(f'  new process: imports + load {t1 - t0:.2f} s,"
                " first call {t2 - t1:.3f} s')"
            )
            subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parent, check=True)


def big_session(pixels: int, captures: int, stripes: int, pitch: float, rng):
    """uint16 samples of `stripes` sweeps, edges `pitch` px apart at the image centre,
    moving ~0.5 px per capture."""
    fx = pixels * 0.9
    u_m = (pixels - 1) / 2
    x = (np.arange(-pixels, pixels, pitch) + 0.3) / fx  # tan of the edge directions
    beta = np.arctan(x)
    refl = np.where(np.arange(x.size + 1) % 2 == 0, 0.06, 0.75)
    pan = np.arange(captures) * (0.5 / fx)  # radians: ~0.5 px per capture at u_m
    image = np.empty((captures * stripes, pixels), dtype=np.uint16)
    block = 200
    for s in range(stripes):
        for r0 in range(0, captures, block):
            p = pan[r0 : r0 + block, None] - pan[captures // 2]
            u = u_m + fx * np.tan(np.clip(beta[None, :] - p, -1.4, 1.4))
            signal = render.render_stripe(u, refl, 0.9, 0.9, pixels)
            image[s * captures + r0 : s * captures + r0 + p.shape[0]] = render.expose(
                signal, rng, 10000, 3, 12, 16
            )
    stripe = np.repeat(np.arange(1, stripes + 1), captures)
    pan_deg = np.tile(np.degrees(pan - pan[captures // 2]), stripes)
    ref = {s + 1: s * captures + captures // 2 for s in range(stripes)}
    return image, stripe, pan_deg, ref, u_m, fx * 1.05


def memory(a) -> None:
    path = a.cache / f"bench_edges_big_{a.pixels}_{a.captures}_{a.stripes}_{a.pitch:g}.npz"
    if not path.exists():
        image, stripe, pan, ref, u_m, fx = big_session(
            a.pixels, a.captures, a.stripes, a.pitch, np.random.default_rng(1)
        )
        a.cache.mkdir(parents=True, exist_ok=True)
        np.savez(path, image=image, stripe=stripe, pan_deg=pan, u_m=u_m, fx=fx)
        print(f"made {path} ({image.nbytes / 1e9:.2f} GB of samples)")
        return  # measure in a fresh process
    z = np.load(path)
    image = z["image"]
    stripe, pan = z["stripe"], z["pan_deg"]
    ref = {int(s): int(np.flatnonzero(stripe == s)[0] + a.captures // 2) for s in np.unique(stripe)}
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    t0, c0 = time.perf_counter(), time.process_time()
    _, obs = edges.extract_session(
        image, stripe, pan, ref, float(z["u_m"]), float(z["fx"]), edges.EdgeSettings()
    )
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    print(
        f"{image.shape[0]} captures x {image.shape[1]} px = {image.size / 1e6:.0f} Mpx "
        f"({image.nbytes / 1e9:.2f} GB {image.dtype}); {len(obs['row'])} observations; "
        f"{seconds:.1f} s = {image.size / 1e6 / seconds:.1f} Mpx/s (CPU {cpu:.1f} s = "
        f"{image.size / 1e6 / cpu:.1f} Mpx/s); peak RSS "
        f"{before:.2f} GB before extraction, {after:.2f} GB after"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="mode", required=True)
    s = sub.add_parser("speed")
    s.add_argument("--sensors", nargs="+", default=list(SENSORS), choices=list(SENSORS))
    s.add_argument("--repeats", type=int, default=5)
    s.add_argument("--first-call", action="store_true")
    m = sub.add_parser("memory")
    m.add_argument("--pixels", type=int, default=16384)
    m.add_argument("--captures", type=int, default=3000)
    m.add_argument("--stripes", type=int, default=10)
    m.add_argument("--pitch", type=float, default=250.0, help="px between edges (250: ~65 a row)")
    for q in (s, m):
        q.add_argument("--cache", type=Path, default=Path("/tmp/linecal-bench"))
    a = p.parse_args()
    speed(a) if a.mode == "speed" else memory(a)


if __name__ == "__main__":
    main()
