"""The head as it is built (issue 22): fits with and without the pan-over-tilt model.

    .venv/bin/python benchmarks/head.py --lenses 08mm 16mm --seeds 20
    .venv/bin/python benchmarks/head.py --seeds 20 --doc docs/benchmarks/accuracy.md

Sessions as a pan-over-tilt head makes them (`linecal.simulate`'s `head`: the camera
sweeps a cone, `linecal.head`), observation level (`benchmarks.obsim`: the exact
edge positions plus 0.03 px of Gaussian edge noise): per seed the tilt readings span
+-`--tilt-span-deg` over the stripes, the reading's zero, the camera's pitch and roll
on the platform are each drawn uniform in +-`--angle-deg`, and the row's offset from
the principal point uniform in +-`--row-offset-px` (not stated to the fit). Each
session is fitted twice (`linefit.fit_session`, no cross-validation):

- "head": session.yaml states `turntable.head: pan_over_tilt`, the fit takes the tilt
  readings and fits the common offset (tilt zero + pitch);
- "today": the same observations without the head (the paper's pan plane).

Per fit: the error of fx and u0 against the truth (px, %), its stated sigma, z =
error / sigma; the spread of the errors over the seeds against the rms of the seeds'
sigmas and of the extended model's Cramer-Rao bounds at the truth (a global the fit
held for want of information free in it with its held share's prior; with --systematic
the smooth error's amplitudes too, with their prior, and the per-capture bound beside
it); the tilt offset's and
the roll's errors in their sigmas. The witness (`--stripes`): today's model fitted to
each stripe alone (the offset held at the truth's 0) reads fx cos(tau_s) (its bias per
stripe against cos(tau_s) - 1). Writes sessions.csv and summary.md into --out; with
--doc, summary.md replaces that page's generated region `--region` (`head`, or one of
the open targets' in docpages.HEAD_REGIONS).

Options for the open targets of issue 22: `--rows-px R ..` fixed row offsets (stated
with `--state-row`), `--systematic N` a systematic pan error of Legendre P1..PN as
accuracy_deg defines it (`simulate.systematic_pan`; with `--gear 0` the sessions are
drawn from the error model the stated sigma claims; with `--whole-error` the per-capture
error and the shapes share the stated accuracy_deg, the whole error as the contract
defines it), `--kind tilt_over_pan`, `--mount`
(the --lenses are catalog mounts: their joint fit, one head per mount), `--models`,
`--axis-offset-mm X Z` the projection centre off the pan axis (head frame),
`--axis-offset-x-sd-mm S` its sideways offset drawn per seed (per mount) normal with
sigma S about X (`draw_axis_offset_x`): the held c_x's share of the stated sigmas
(`linefit.fit.held_sigma`) claims S = range_offset_x_mm / HELD_RANGE_SIGMAS;
`--board-yaw-sd-deg S` the board's common yaw (geometry.board_yaw_deg) drawn per seed
normal with sigma S (`draw_board_yaw_deg`; the fit's board prior claims mrcal_fit
psi_prior_deg), the stripes' yaws about it (with --mount each session's on its own);
`--psi-prior-deg P` the fit's (and the bound's) common yaw prior mrcal_fit psi_prior_deg.

Issue 22's done-when (docs/benchmarks/accuracy.md `head-stated`): `--rendered N` the
first N seeds also rendered through the edge stage (`benchmarks.sessions.rendered`; with
`--seeds 0` rendered only; their rows carry `edge_truth`'s edge noise against the truth),
`--recommend` the answer of record too (`recommended_row`), `--first-seed K` more
seeds of a run, `--summarise CSV ..` one table of earlier runs' rows (no fits).
"""

from __future__ import annotations

import argparse
import copy
import csv
import itertools
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks import docpages, methods, obsim
from benchmarks import sessions as bench_sessions
from linecal import config as linecal_config
from linecal import head, linefit, simulate
from linecal.errors import LinecalError
from linecal.linefit.bound import true_tilt_offset_deg
from linecal.linefit.problem import ROLL, TILT_OFFSET, legendre_shapes
from linecal.workflow.steps import no_result_block

ROOT = Path(__file__).resolve().parents[1]
DOC_REGION = "head"  # its default generated region of the --doc page (docpages.HEAD_REGIONS)
EDGE_NOISE_PX = 0.03
GEAR_PERIODS_DEG = (60.0, 180.0)  # the smooth turntable error's period (`draw_gear`)


def draw_head(rng, span_deg: float, angle_deg: float, row_px: float, row=None, kind=None):
    """One seed's head: spec["head"] of `linecal.simulate`; the row's offset uniform in
    +-row_px, or `row` (px) when given (the same draws either way), stated in
    session.yaml when `row` is given with --state-row; `kind` the head (pan_over_tilt)."""
    a = rng.uniform(-angle_deg, angle_deg, 3)
    drawn = float(rng.uniform(-row_px, row_px))
    return {
        "kind": kind or "pan_over_tilt",
        "tilt_span_deg": float(span_deg),
        "tilt_offset_deg": float(a[0]),
        "pitch_deg": float(a[1]),
        "roll_deg": float(a[2]),
        "row_offset_px": drawn if row is None else float(row),
    }


def draw_axis_offset_x(seed: int, sd_mm: float) -> float:
    """One seed's sideways offset of the projection centre (head frame x, mm): normal with
    sigma sd_mm, from its own stream, so that every other draw of the seed is the same
    with or without it."""
    return float(np.random.default_rng([seed, 22, 1]).normal(0.0, sd_mm))


def draw_board_yaw_deg(seed: int, sd_deg: float) -> float:
    """One seed's common board yaw (deg, geometry.board_yaw_deg: every stripe's yaw is
    drawn about it, `simulate`'s `_place_stripe`): normal with sigma sd_deg about the
    board facing its edges (the fit's board prior's mean), from its own stream, so that
    every other draw of the seed is the same with or without it."""
    return float(np.random.default_rng([seed, 22, 2]).normal(0.0, sd_deg))


def axis_offset_mm(spec: dict, seed: int, args) -> list[float]:
    """The head frame's (x, z) of the projection centre, mm: --axis-offset-mm or the
    lens's, x moved by a draw of --axis-offset-x-sd-mm."""
    x, z = args.axis_offset_mm or spec["geometry"]["axis_offset_mm"]
    if args.axis_offset_x_sd_mm:
        x += draw_axis_offset_x(seed, args.axis_offset_x_sd_mm)
    return [float(x), float(z)]


def axis_columns(spec: dict) -> dict:
    """sessions.csv's cells of the projection centre's true head-frame offset (mm)."""
    x, z = spec["geometry"]["axis_offset_mm"]
    return {"true_axis_x_mm": float(x), "true_axis_z_mm": float(z)}


def draw_gear(rng: np.random.Generator, accuracy_deg: float, gear: float) -> dict:
    """One seed's smooth turntable error (`linecal.simulate`'s periodic pan error): `gear`
    x accuracy_deg in amplitude, a period uniform in GEAR_PERIODS_DEG (a third of a
    period to a few over a lens's sweep), its phase the simulator's own draw. What
    the fit's stated sigma allows for (`linefit.fit.systematic_pan_sigma`: smooth
    errors with accuracy_deg at the sweep's ends), now in the data."""
    period = float(rng.uniform(*GEAR_PERIODS_DEG))
    return {"periodic_amplitude_deg": gear * float(accuracy_deg), "periodic_period_deg": period}


def pan_error_label(args) -> str:
    """The turntable error of the sessions in a table cell: "iid" (per capture only), or
    with "+ smooth Nx" (`--gear`) and "+ P1-PN" (`--systematic`, "whole" with
    --whole-error)."""
    out = "iid"
    out += f" + smooth {args.gear:g}x" if args.gear else ""
    out += f" + P1-P{args.systematic}" if args.systematic else ""
    return out + (" (whole)" if args.whole_error else "")


def drawn_share(args) -> float:
    """The simulator's turntable.accuracy_deg over the stated one: 1, or with
    --whole-error 1 / sqrt(1 + --systematic), so that the per-capture error (drawn at
    it) and each of the Legendre shapes (drawn at it) share the stated 1-sigma of a
    reading's whole error at the sweep's ends (docs/session-format.md), one part each."""
    return 1.0 / math.sqrt(1 + args.systematic) if args.whole_error else 1.0


def without_head(meta: dict, obs: dict, tilts: bool = True) -> tuple[dict, dict]:
    """The session as the paper's model sees it: no turntable.head; the tilt column kept
    where the logged tilt differs between stripes (as `linecal.head.with_tilt` gives it:
    the fit reports the bias a cone would leave) unless not `tilts`."""
    meta = copy.deepcopy(meta)
    meta["turntable"].pop("head", None)
    varies = "tilt_deg" in obs and np.ptp(obs["tilt_deg"]) > head.TILT_SAME_DEG
    return meta, {k: v for k, v in obs.items() if (tilts and varies) or k != "tilt_deg"}


def fit_row(fit, truth: dict) -> dict:
    """Errors and stated sigmas of one fit."""
    block = fit.to_dict()
    if not fit.converged or not block["fx_sigma_px"]:
        return {"converged": False, "error": fit.message or "no sigma"}
    intr = truth["intrinsics"]
    fx_err = fit.fx_px - intr["fx_px"]
    u0_err = fit.u0_px - intr["u0_px"]
    row = {
        "converged": bool(fit.converged),
        "fx_err_px": fx_err,
        "fx_err_pct": 100 * fx_err / intr["fx_px"],
        "fx_sigma_px": block["fx_sigma_px"],
        "fx_z": fx_err / block["fx_sigma_px"],
        "u0_err_px": u0_err,
        "u0_sigma_px": block["u0_sigma_px"],
        "u0_z": u0_err / block["u0_sigma_px"],
        "held": " ".join(sorted(fit.held)),
        # the stated sigma's shares (`linefit.fit`): held globals, smooth turntable error
        "fx_free_sigma_px": fit.sigmas["fx"],
        "fx_systematic_px": fit.systematic_pan_sigma_px.get("fx", 0.0),
        "fx_held_px": math.sqrt(
            max(
                fit.held_sigma_px.get("fx", 0.0) ** 2
                - fit.systematic_pan_sigma_px.get("fx", 0.0) ** 2
                - fit.yaw_branch_px.get("fx", 0.0) ** 2,
                0,
            )
        ),
        "fx_yaw_branch_px": fit.yaw_branch_px.get("fx", 0.0),  # `fit.with_yaw_branch_share`
    }
    bias = fit.unstated_head_px  # no head stated: the answer of record widened by it
    if bias:
        row["fx_z_widened"] = fx_err / math.hypot(block["fx_sigma_px"], bias["fx"])
        row["u0_z_widened"] = u0_err / math.hypot(block["u0_sigma_px"], bias["u0"])
    true = {
        TILT_OFFSET: true_tilt_offset_deg(fit.problem, truth["head"]),
        ROLL: truth["head"]["roll_deg"],
    }
    stated = fit.stated_sigmas()  # with an unstated row offset's share
    for name in (n for n in (TILT_OFFSET, ROLL) if n in fit.values):
        sigma = stated.get(name)
        err = fit.values[name] - true[name]
        row[f"{name}_err_deg"] = err
        row[f"{name}_sigma_deg"] = sigma
        row[f"{name}_z"] = err / sigma if sigma else math.nan
    return row


def fit_settings(args, **given) -> linefit.FitSettings:
    """The benchmark's fit settings: no cross-validation, the smooth error's amplitudes
    estimated as `--estimate-shapes` says (set, not the config's auto, so a recorded
    command keeps its meaning), `--psi-prior-deg` the board's common yaw prior (the
    fit's and the bound's), and `given`."""
    settings = linefit.FitSettings(
        cross_validation=False, systematic_pan_estimate=args.estimate_shapes, **given
    )
    if args.psi_prior_deg is None:
        return settings
    return replace(settings, psi_prior_deg=args.psi_prior_deg)


def simulated(
    simulation: dict, lens: str, seed: int, args, span_deg: float, row=None, rendered=False
):
    """(spec, sim, edges, obs) of one seed's session (`run_session`'s draws): the
    simulated session (rendered too where `rendered`) and its observations with
    EDGE_NOISE_PX of edge noise; session.yaml states turntable.accuracy_deg as the
    lens's, the simulator drew it at its `drawn_share`."""
    spec, seeds = simulate.session_spec(simulation, lens, seed)
    if args.stride:
        spec["turntable"]["sweep_stride_steps"] = args.stride
    spec["geometry"]["axis_offset_mm"] = axis_offset_mm(spec, seed, args)
    if args.board_yaw_sigma_deg is not None:  # the stripes' yaw draws scaled: the same seeds
        spec["geometry"]["board_yaw_sigma_deg"] = args.board_yaw_sigma_deg
    if args.board_yaw_sd_deg:  # the board's common yaw, its own stream
        spec["geometry"]["board_yaw_deg"] = draw_board_yaw_deg(seed, args.board_yaw_sd_deg)
    rng = np.random.default_rng([seed, 22])
    spec["head"] = draw_head(rng, span_deg, args.angle_deg, args.row_offset_px, row, args.kind)
    spec["head"]["state_row_offset"] = row is not None and args.state_row
    spec["turntable"] |= draw_gear(rng, spec["turntable"]["accuracy_deg"], args.gear)
    spec["turntable"]["systematic_shapes"] = args.systematic  # `simulate.systematic_pan`
    stated_deg = float(spec["turntable"]["accuracy_deg"])
    spec["turntable"]["accuracy_deg"] = stated_deg * drawn_share(args)
    sim = simulate.simulate_session(spec, seeds, make_image=rendered)
    sim.meta["turntable"]["accuracy_deg"] = stated_deg  # what session.yaml states
    edges, obs = obsim.observe(sim, EDGE_NOISE_PX, rng)
    return spec, sim, edges, obs


def run_session(
    simulation: dict, lens: str, seed: int, args, span_deg: float, row=None, rendered=False
) -> list[dict]:
    """The fits of one seed's session (one row per model); `row`: a fixed row offset;
    `rendered`: the session's captures rendered and run through the edge stage
    (`benchmarks.sessions.rendered`; the bound then at the fit's measured noise)."""
    spec, sim, edges, obs = simulated(simulation, lens, seed, args, span_deg, row, rendered)
    ideal, noise = obs, EDGE_NOISE_PX  # the bound's observations and edge noise
    base = {"lens": lens, "seed": seed, "row": "drawn" if row is None else f"{row:g}"}
    base |= {"data": "rendered" if rendered else "observations", "pan_error": pan_error_label(args)}
    base |= {f"true_{k}": v for k, v in spec["head"].items()}
    base |= axis_columns(spec)
    meta = sim.meta
    if rendered:  # the bound: noise-free observations of the truth (the tracker's ids differ)
        ideal = obsim.observe(sim, 0.0, np.random.default_rng(0))[1]
        view = bench_sessions.rendered(sim, None)[0]
        if view.edges is None:
            return [
                base | {"model": m, "converged": False, "error": view.failure} for m in args.models
            ]
        edges, obs, meta = view.edges, view.obs, view.meta
        base |= edge_truth(sim, obs)
    # widen: today's fit reports the bias an unstated head leaves (mrcal_fit unstated_head)
    settings = fit_settings(args, unstated_head="widen", systematic_psi_flip=args.psi_flip)
    truth = obsim.truth_geometry(sim)
    rows = []
    fits = {"head": (meta, obs, ideal), "today": (*without_head(meta, obs), ideal)}
    for model, (meta_m, o, o_ideal) in ((m, fits[m]) for m in args.models):
        cv = args.recommend and model == "head"  # the answer of record needs the halves
        try:
            t0 = time.perf_counter()
            fit = linefit.fit_session(o, meta_m, replace(settings, cross_validation=cv))
            runtime = {"runtime_s": time.perf_counter() - t0}
            out = base | {"model": model} | fit_row(fit, sim.truth) | runtime
            out |= shape_columns(fit, sim) if out["converged"] else {}
            out |= {"fit_noise_px": fit.noise_px} if rendered else {}  # against edge_truth's
            if model == "head" and out["converged"]:
                sigma_u = fit.noise_px if rendered else noise
                shapes, drawn = args.systematic, board_drawn_deg(spec, args.board_yaw_sd_deg)
                out |= _bound(fit, o_ideal, meta_m, truth, settings, sigma_u, shapes, drawn)
            if cv:  # converged or not: the calibration stage's answer of record
                sigma_u = fit.noise_px if rendered else noise
                out |= recommended_row(fit.to_dict(), edges, meta_m, sim.truth, sigma_u)
                out["cv_ok"] = None if fit.cross_validation is None else fit.cross_validation.ok
            rows.append(out)
        except LinecalError as e:
            out = base | {"model": model, "converged": False, "error": e.problem}
            if cv:  # the block the calibration stage writes for a fit that raised
                block = no_result_block(e, o, meta_m, settings)
                out |= recommended_row(block, edges, meta_m, sim.truth, noise) | {"cv_ok": None}
            rows.append(out)
    return rows


def shape_columns(fit, sim) -> dict:
    """Where the fit estimated the smooth error's amplitudes (--estimate-shapes: mrcal_fit
    systematic_pan_estimate): each one's error against the drawn error (in accuracy_deg)
    and z, the drawn error (`psi_decision.drawn_error_deg`, a cubic in the reading) put
    in the fit's Legendre shapes of its readings (`legendre_shapes`, and a constant) by
    least squares: exact for P1..P3."""
    from benchmarks.psi_decision import drawn_error_deg  # it imports this module

    p = fit.problem
    if not p.n_shapes:
        return {}
    shapes = legendre_shapes(p.reading_deg, p.n_shapes)
    basis = np.column_stack([np.ones(p.n_obs), *shapes])
    true = np.linalg.lstsq(basis, drawn_error_deg(sim, p), rcond=None)[0][1:]
    out = {}
    for n, (name, t) in enumerate(zip(p.shape_names, true, strict=True), start=1):
        err = fit.values[name] - t
        out[f"shape_err_P{n}"] = err / p.accuracy_deg
        out[f"shape_z_P{n}"] = err / fit.sigmas[name]
    return out


def edge_truth(sim, obs: dict) -> dict:
    """sessions.csv's cells of a rendered session's edge positions against the truth: each
    observation matched to the nearest true edge of its capture (`sim.sweeps`' u_true_px),
    the rms of u_px - u_true (the edge stage's real noise, against the fit's noise_px), and
    how many tracks meet more than one true edge (the tracker's swaps)."""
    err, track, true_edge = [], [], []
    row0 = 0
    for stripe, sweep in enumerate(sim.sweeps, start=1):
        u_true = sweep["u_true_px"]
        sel = np.flatnonzero(obs["stripe"] == stripe)
        near = np.abs(u_true[obs["row"][sel] - row0] - obs["u_px"][sel, None])
        j = np.nanargmin(near, axis=1)
        err.append(obs["u_px"][sel] - u_true[obs["row"][sel] - row0, j])
        track.append(obs["edge"][sel] + stripe * (1 << 20))
        true_edge.append(j + stripe * (1 << 20))
        row0 += u_true.shape[0]
    err, track, true_edge = (np.concatenate(v) for v in (err, track, true_edge))
    tracks = np.unique(np.stack([track, true_edge]), axis=1)[0]  # one per (track, edge) met
    swapped = int(np.count_nonzero(np.unique(tracks, return_counts=True)[1] > 1))
    return {"edge_error_rms_px": float(np.sqrt(np.mean(err**2))), "tracks_swapped": swapped}


def recommended_row(
    fit_block: dict, edges: dict, meta: dict, truth: dict, u_sigma_px: float
) -> dict:
    """The answer of record (`linecal.recommend`) of the session: the fit's mrcal block
    (`fit_block`: converged or not, or a failed fit's, `failed_fit_block`) and the paper
    block as the workflow's solve_paper writes it (`methods.paper_block`), through
    calibration.yaml's reader, as the calibration stage chooses
    (`methods.answer_of_record`); its method, z = error / its own sigma, error and sigma."""
    blocks = methods.paper_block(edges, meta, u_sigma_px)
    solved = bool(blocks[0].get("converged"))
    rec = methods.answer_of_record(fit_block, blocks, meta)
    intr = truth["intrinsics"]
    out = {"rec_method": rec["method"], "paper_converged": solved}
    if rec["method"] != "none":
        for q in ("fx", "u0"):
            err = rec[f"{q}_px"] - intr[f"{q}_px"]
            out |= {f"rec_{q}_err_px": err, f"rec_{q}_sigma_px": rec[f"{q}_sigma_px"]}
            out[f"rec_{q}_z"] = err / rec[f"{q}_sigma_px"]
    return out


def mount_sessions(simulation: dict, lens: str, seed: int, args, span_deg: float):
    """Mount `seed` of catalog entry `lens` as `run_mount` fits it: ([(obs, meta)], [(obs,
    meta, truth_geometry)], the simulations, the head drawn for the mount, the last
    session's spec)."""
    mount = simulation["catalog"][lens]["mount"]
    n = int(mount.get("sessions_per_mount", len(mount["distances_mm"])))
    rng = np.random.default_rng([seed, 22])
    head_spec = draw_head(rng, span_deg, args.angle_deg, args.row_offset_px, None, args.kind)
    sessions, items, sims, spec = [], [], [], None
    for index in range(n * (seed - 1) + 1, n * seed + 1):
        spec, seeds = simulate.session_spec(simulation, lens, index)
        if args.stride:
            spec["turntable"]["sweep_stride_steps"] = args.stride
        spec["geometry"]["axis_offset_mm"] = axis_offset_mm(spec, seed, args)
        spec["head"] = head_spec
        spec["turntable"]["systematic_shapes"] = args.systematic
        if args.board_yaw_sd_deg:  # the board placed anew at each distance: its own yaw
            spec["geometry"]["board_yaw_deg"] = draw_board_yaw_deg(index, args.board_yaw_sd_deg)
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        _, obs = obsim.observe(sim, EDGE_NOISE_PX, rng)
        sessions.append((obs, dict(sim.meta)))
        items.append((obs, dict(sim.meta), obsim.truth_geometry(sim)))
        sims.append(sim)
    return sessions, items, sims, head_spec, spec


def run_mount(simulation: dict, lens: str, seed: int, args, span_deg: float) -> list[dict]:
    """The joint fit of mount `seed` of catalog entry `lens` (its sessions at every
    distance, one head drawn for the mount: the same camera on the same platform), on
    the head (`linefit.fit_mount`), with the joint model's bound at the truth (with
    --systematic each session's smooth-error amplitudes nuisance unknowns with their
    prior, `shapes`, and the per-capture bound in the `_iid_` cells): one row."""
    sessions, items, sims, head_spec, spec = mount_sessions(simulation, lens, seed, args, span_deg)
    sim = sims[-1]
    base = {"lens": lens, "seed": seed, "row": "drawn", "data": "observations", "model": "mount"}
    base["pan_error"] = pan_error_label(argparse.Namespace(**{**vars(args), "gear": 0}))
    base |= {f"true_{k}": v for k, v in head_spec.items()}
    base |= axis_columns(spec)
    settings = fit_settings(args)
    try:
        fit = linefit.fit_mount(sessions, settings)
    except LinecalError as e:
        return [base | {"converged": False, "error": e.problem}]
    intr, s = sim.truth["intrinsics"], fit.stated_sigmas()
    row = base | {
        "converged": bool(fit.converged),
        "fx_err_px": fit.values["fx"] - intr["fx_px"],
        "fx_err_pct": 100 * (fit.values["fx"] / intr["fx_px"] - 1),
        "fx_sigma_px": s["fx"],
        "fx_free_sigma_px": fit.sigmas["fx"],
        # the stated sigma's shares (`linefit.mount`): the smooth turntable error's, the rest
        "fx_systematic_px": fit.systematic_pan_share.get("fx", 0.0),
        "fx_held_px": math.sqrt(
            max(fit.held_sigma_px["fx"] ** 2 - fit.systematic_pan_share.get("fx", 0.0) ** 2, 0)
        ),
        "fx_z": (fit.values["fx"] - intr["fx_px"]) / s["fx"],
        "u0_err_px": fit.values["u0"] - intr["u0_px"],
        "u0_sigma_px": s["u0"],
        "u0_z": (fit.values["u0"] - intr["u0_px"]) / s["u0"],
        **{f"board_yaw_deg_{i}": v for i, v in enumerate(fit.board_yaw_deg, start=1)},
        **{
            f"board_matched_{i}": (r["board_layout"] or {}).get("stripes_matched", 0)
            for i, r in enumerate(fit.sessions, start=1)
        },
    }
    problem = fit.session_fits[0].problem
    true = {
        TILT_OFFSET: true_tilt_offset_deg(problem, sim.truth["head"]),
        ROLL: head_spec["roll_deg"],
    }
    for name in (n for n in (TILT_OFFSET, ROLL) if s.get(n)):
        row[f"{name}_err_deg"] = fit.values[name] - true[name]
        row[f"{name}_sigma_deg"] = s[name]
        row[f"{name}_z"] = (fit.values[name] - true[name]) / s[name]
        row[f"{name}_covariance_z"] = (fit.values[name] - true[name]) / fit.sigmas[name]
    try:
        b = linefit.cramer_rao_bound_mount(
            items,
            EDGE_NOISE_PX,
            tuple(fit.free_names),
            replace(settings, systematic_pan_estimate=False),  # the shapes: `shapes`
            fit.psi_free,
            args.systematic,
        )
        row |= {"fx_bound_px": b["fx"], "u0_bound_px": b["u0"]}
        if args.systematic:  # the per-capture bound beside it (`_bound`'s `_iid_` cells)
            row |= {f"{q}_bound_iid_px": b["without_shapes"][q] for q in ("fx", "u0")}
        row |= {f"{TILT_OFFSET}_bound_deg": b[TILT_OFFSET]} if TILT_OFFSET in b else {}
    except (LinecalError, np.linalg.LinAlgError):
        pass  # no bound: the row's cells stay empty
    return [row]


def board_drawn_deg(spec: dict, common_sd_deg: float | None = None) -> tuple[float, float]:
    """(common yaw, each stripe's normal): the 1-sigmas (deg) with which the simulator
    drew the board about the fit's prior mean: the common yaw geometry.board_yaw_deg
    drawn with sigma common_sd_deg (--board-yaw-sd-deg, `draw_board_yaw_deg`; none
    drawn without it: the catalog's 0), each stripe's yaw normal about it with sigma
    geometry.board_yaw_sigma_deg (`simulate`'s `_place_stripe`)."""
    return float(common_sd_deg or 0.0), float(spec["geometry"]["board_yaw_sigma_deg"])


def _bound(
    fit,
    obs: dict,
    meta: dict,
    truth: dict,
    settings,
    noise_px: float,
    shapes: int = 0,
    board_drawn_deg: tuple[float, float] | None = None,
) -> dict:
    """The Cramer-Rao bound of the extended model at the truth, with the fit's free
    globals and psi_s (`linefit.cramer_rao_bound`), at edge noise noise_px; a global
    the fit held for lack of information free with the prior its held share claims
    (`held`: the Bayesian bound; held by the settings or the missing distance: held);
    with `shapes` (the sessions drawn with --systematic) the smooth error's Legendre
    amplitudes too, each with its prior (`shapes`), and the per-capture bound without
    them in the `_iid_` cells, each amplitude's sd after the data in `shape_sd_Pn`; with
    `board_drawn_deg` the fit's expected spread at the simulator's board (`at_draw`) in
    the `_at_draw_` cells."""
    b = linefit.cramer_rao_bound(
        obs,
        meta,
        truth,
        noise_px,
        free_names=tuple(fit.free_names),
        settings=replace(settings, systematic_pan_estimate=False),  # the shapes: `shapes`
        psi_free=fit.psi_free,
        held=tuple(fit.held),
        shapes=shapes,
        board_drawn_deg=board_drawn_deg,
    )
    out = {"fx_bound_px": b["fx"], "u0_bound_px": b["u0"], "model_rms_px": b["model_rms_px"]}
    if "at_draw" in b:
        out |= {f"{q}_at_draw_px": b["at_draw"][q] for q in ("fx", "u0")}
    if b["shape_sd"]:
        out |= {f"{q}_bound_iid_px": b["without_shapes"][q] for q in ("fx", "u0")}
        out |= {f"shape_sd_P{n}": sd for n, sd in enumerate(b["shape_sd"], start=1)}
    return out | ({f"{TILT_OFFSET}_bound_deg": b[TILT_OFFSET]} if TILT_OFFSET in b else {})


def stripe_witness(simulation: dict, lens: str, seed: int, span_deg: float) -> list[dict]:
    """Today's model on each stripe alone of a head with no offset, pitch, roll or row
    offset (c held at the truth, 0): fx_s / fx - 1 against cos(tau_s) - 1."""
    spec, seeds = simulate.session_spec(simulation, lens, seed)
    spec["head"] = {"kind": "pan_over_tilt", "tilt_span_deg": float(span_deg)}
    spec["geometry"]["axis_offset_mm"] = [0.0, 0.0]
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    _, obs = obsim.observe(sim, EDGE_NOISE_PX, np.random.default_rng([seed, 23]))
    meta, obs = without_head(sim.meta, obs, tilts=False)
    settings = linefit.FitSettings(
        cross_validation=False, fit_axis_offset_z="hold", fit_axis_offset_x="hold"
    )
    fx = sim.truth["intrinsics"]["fx_px"]
    rows = []
    for s, st in enumerate(sim.truth["geometry"]["stripes"], start=1):
        keep = obs["stripe"] == s
        fit = linefit.fit_session({k: v[keep] for k, v in obs.items()}, meta, settings)
        rows.append(
            {
                "lens": lens,
                "seed": seed,
                "stripe": s,
                "tilt_deg": st["tilt_deg"],
                "fx_bias_pct": 100 * (fit.fx_px / fx - 1),
                "fx_sigma_pct": 100 * fit.stated_sigmas()["fx"] / fx,
                "cos_tilt_minus_1_pct": 100 * (math.cos(math.radians(st["tilt_deg"])) - 1),
            }
        )
    return rows


def _stats(rows: list[dict], key: str):
    v = np.array([r[key] for r in rows if r.get("converged") and np.isfinite(r.get(key, np.nan))])
    return v


def _mean(rows: list[dict], key: str) -> float:
    """The mean of `key` over the converged rows, nan where none has it (rows of runs
    before the column: `--summarise`)."""
    v = _stats(rows, key)
    return float(v.mean()) if v.size else math.nan


def _rms(v: np.ndarray) -> float:
    """The root mean square of v: the spread a set of zero-mean errors of these 1-sigmas
    has (where the seeds' sigmas differ, e.g. c_x held in some and free in others, their
    mean understates it)."""
    return float(np.sqrt(np.mean(np.square(v))))


def _ratio(spread: float, bounds: np.ndarray) -> str:
    """A table cell: the spread over the rms of the seeds' bounds (`_rms`), or -."""
    return f" {spread / _rms(bounds):.2f} |" if bounds.size else " - |"


def _iid_ratios(spread: float, u_spread: float, sel: list[dict]) -> str:
    """A table cell: fx and u0 spread over the rms of the per-capture bounds (the smooth
    error known: `_bound`'s `_iid_` cells), or - where the bound had no shapes."""
    fx, u0 = _stats(sel, "fx_bound_iid_px"), _stats(sel, "u0_bound_iid_px")
    if not fx.size:
        return " - |"
    return f" {spread / _rms(fx):.2f}, {u_spread / _rms(u0):.2f} |"


def _at_draw_ratios(spread: float, u_spread: float, sel: list[dict]) -> str:
    """A table cell: fx and u0 spread over the rms of the fit's expected spreads at the
    simulator's board (`_bound`'s `_at_draw_` cells), or - where not computed."""
    fx, u0 = _stats(sel, "fx_at_draw_px"), _stats(sel, "u0_at_draw_px")
    if not fx.size:
        return " - |"
    return f" {spread / _rms(fx):.2f}, {u_spread / _rms(u0):.2f} |"


def _recommended_z(sel: list[dict]) -> str:
    """A table cell: max |z| of the answer of record's fx and u0 in its own sigmas over
    every seed whose answer was computed (`recommended_row`: the fit converged or not),
    and how many answers are which method, or - where not computed."""
    done = [r for r in sel if r.get("rec_method")]
    if not done:
        return " - |"
    z = {q: [abs(r[f"rec_{q}_z"]) for r in done if f"rec_{q}_z" in r] for q in ("fx", "u0")}
    counts = ", ".join(
        f"{m} {sum(r['rec_method'] == m for r in done)}"
        for m in ("mrcal", "paper", "none")
        if any(r["rec_method"] == m for r in done)
    )
    head = f"{max(z['fx']):.1f}, {max(z['u0']):.1f}" if z["fx"] else "-, -"
    return f" {head} ({counts} of {len(done)}) |"


SHARES = ("fx_free_sigma_px", "fx_held_px", "fx_systematic_px", "fx_yaw_branch_px")


def _widened_z(sel: list[dict]) -> str:
    """A table cell: max |z| of fx and u0 with the sigmas widened by the fit's
    unstated-head bias (recommend's answer of record), or - where not widened."""
    zf, zu = _stats(sel, "fx_z_widened"), _stats(sel, "u0_z_widened")
    return f" {np.abs(zf).max():.1f}, {np.abs(zu).max():.1f} |" if zf.size else " - |"


def command(args) -> str:
    """The benchmark's arguments as given (summary.md's first line)."""
    out = (
        f"--lenses {' '.join(args.lenses)} --seeds {args.seeds} --tilt-span-deg "
        + " ".join(f"{x:g}" for x in args.tilt_span_deg)
        + f" --angle-deg {args.angle_deg:g} --row-offset-px {args.row_offset_px:g} "
        f"--gear {args.gear:g}"
    )
    if args.rows_px is not None:
        out += " --rows-px " + " ".join(f"{r:g}" for r in args.rows_px)
        out += " --state-row" if args.state_row else ""
    out += f" --stride {args.stride}" if args.stride else ""
    out += f" --systematic {args.systematic}" if args.systematic else ""
    if args.board_yaw_sigma_deg is not None:
        out += f" --board-yaw-sigma-deg {args.board_yaw_sigma_deg:g}"
    out += f" --board-yaw-sd-deg {args.board_yaw_sd_deg:g}" if args.board_yaw_sd_deg else ""
    out += f" --psi-prior-deg {args.psi_prior_deg:g}" if args.psi_prior_deg is not None else ""
    out += " --whole-error" if args.whole_error else ""
    out += f" --kind {args.kind}" if args.kind != "pan_over_tilt" else ""
    out += " --mount" if args.mount else ""
    if args.axis_offset_mm is not None:
        out += " --axis-offset-mm " + " ".join(f"{v:g}" for v in args.axis_offset_mm)
    if args.axis_offset_x_sd_mm:
        out += f" --axis-offset-x-sd-mm {args.axis_offset_x_sd_mm:g}"
    out += " --models " + " ".join(args.models) if args.models != ["head", "today"] else ""
    out += f" --rendered {args.rendered}" if args.rendered else ""
    out += f" --first-seed {args.first_seed}" if args.first_seed != 1 else ""
    out += " --recommend" if args.recommend else ""
    out += " --estimate-shapes" if args.estimate_shapes else ""
    return out + f" --stripes {args.stripes}"


def board_words(args) -> str:
    """The drawn common board yaw in words (with its comma), or ""."""
    if not args.board_yaw_sd_deg:
        return ""
    return (
        "the board's common yaw (geometry.board_yaw_deg, each stripe's drawn about it) "
        f"normal with sigma {args.board_yaw_sd_deg:g} deg per "
        f"{'session' if args.mount else 'seed'}, "
    )


def offset_words(args) -> str:
    """The drawn sideways offset of the projection centre in words (with its comma), or ""."""
    if not args.axis_offset_x_sd_mm:
        return ""
    return (
        "the projection centre's sideways offset (head frame x) normal with sigma "
        f"{args.axis_offset_x_sd_mm:g} mm per {'mount' if args.mount else 'seed'}, "
    )


def data_words(args) -> str:
    """The sessions' data in words: observation level, with the rendered seeds (or only
    rendered seeds, `--seeds 0`)."""
    if not args.seeds and args.rendered:
        return (
            f"every session rendered through the edge stage (`rendered`, {args.rendered} "
            "seeds; no observation-level seeds)"
        )
    words = f"observation level ({EDGE_NOISE_PX} px edge noise)"
    if args.rendered:
        words += f" and {args.rendered} seeds rendered through the edge stage (`rendered`)"
    return words


def turntable_words(args) -> str:
    """The turntable error the sessions carry, in words."""
    share = f"{drawn_share(args):.3g} x " if args.whole_error else ""
    words = [f"iid pan noise of {share}turntable.accuracy_deg per capture"]
    if args.gear:
        words.append(
            f"a smooth pan error of {args.gear:g} x turntable.accuracy_deg (period "
            f"{GEAR_PERIODS_DEG[0]:g} to {GEAR_PERIODS_DEG[1]:g} deg)"
        )
    if args.systematic:
        words.append(
            f"a systematic error of Legendre P1..P{args.systematic} over the sweep, each "
            f"amplitude (at the sweep's ends) normal with sigma {share}turntable.accuracy_deg "
            "(`simulate.systematic_pan`)"
        )
    if args.whole_error:
        words.append("the reading's whole error at the sweep's ends 1 x turntable.accuracy_deg")
    return ", ".join(words)


def bound_words(args) -> str:
    """What the bound columns' bound is, in words (with a leading space), where the
    bound has the smooth error (`--systematic`)."""
    if not args.systematic:
        return ""
    common = "no common yaw: the yaw prior's mean"
    prior = args.psi_prior_deg
    prior = linefit.FitSettings().psi_prior_deg if prior is None else prior
    if args.board_yaw_sd_deg:
        common = f"about a common yaw normal with sigma {args.board_yaw_sd_deg:g} deg"
    if args.mount:
        return (
            " The bound (`linefit.cramer_rao_bound_mount` at the truth, Bayesian): the "
            "per-capture error and each session's own smooth-error Legendre "
            f"P1..P{args.systematic} amplitudes, each a nuisance parameter with its prior "
            "(normal, sigma turntable.accuracy_deg at its sweep's ends; the sessions' "
            "errors independent: the contract's error model); the per-capture bound: the "
            "same with the smooth error known (the bound without `shapes`)."
        )
    return (
        " The bound (`linefit.cramer_rao_bound` at the truth, Bayesian): the per-capture "
        "error, the held globals' prior and the smooth error's Legendre "
        f"P1..P{args.systematic} amplitudes, each a nuisance parameter with its prior "
        "(normal, sigma turntable.accuracy_deg at the sweep's ends: the contract's error "
        "model); the per-capture bound: the same with the smooth error known (the bound "
        "without `shapes`); expected at the drawn board: the fit's spread the bound's model "
        "predicts where the board is drawn as the simulator draws it (each stripe's yaw "
        f"normal with sigma geometry.board_yaw_sigma_deg, {common}) rather than from the "
        f"fit's prior (common yaw {prior:g} deg; `at_draw`, not a bound)."
    )


def table(rows: list[dict], args) -> list[str]:
    """summary.md's table (after a blank line): one line per lens, data, tilt span, row and
    model of `rows`."""
    out = [
        "",
        "| lens | data | pan error | tilt span (deg) | row (px) | model | fits "
        "| mean fx error (px, %) "
        "| fx spread (px) | rms fx sigma (px) | spread / sigma | spread / free sigma "
        "| fx z: rms, max abs "
        "| mean u0 error (px) | u0 spread (px) | rms u0 sigma (px) | u0 spread / sigma "
        "| u0 z: rms, max abs "
        "| tilt offset z: rms, max abs | roll: max abs z | fx spread / bound "
        "| u0 spread / bound | spread / per-capture bound: fx, u0 "
        "| spread / expected at the drawn board: fx, u0 "
        "| mean fx sigma shares: free, held, systematic, yaw branch (px) "
        "| today widened: max abs z fx, u0 | recommended: max abs z fx, u0 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- "
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    row_keys = list(dict.fromkeys(r["row"] for r in rows))
    datas = list(dict.fromkeys(r.get("data", "observations") for r in rows))
    errors = list(dict.fromkeys(r.get("pan_error", "") for r in rows))
    for lens, data, error, span, row, model in itertools.product(
        args.lenses, datas, errors, args.tilt_span_deg, row_keys, ("today", "head", "mount")
    ):
        sel = [
            r
            for r in rows
            if r["lens"] == lens
            and r.get("data", "observations") == data
            and r.get("pan_error", "") == error
            and r["model"] == model
            and r["true_tilt_span_deg"] == span
            and r["row"] == row
        ]
        if not sel:
            continue
        lead = f"| {lens} | {data} | {error} | {span:g} | {row} | {model} |"
        fx, fxs = _stats(sel, "fx_err_px"), _stats(sel, "fx_sigma_px")
        pct = _stats(sel, "fx_err_pct")
        u0, u0s = _stats(sel, "u0_err_px"), _stats(sel, "u0_sigma_px")
        zf, zu = _stats(sel, "fx_z"), _stats(sel, "u0_z")
        zt, zr = _stats(sel, "tilt_offset_z"), _stats(sel, "roll_z")
        if not fx.size:
            out.append(f"{lead} 0 of {len(sel)} |" + " |" * 19 + _recommended_z(sel))
            continue
        spread = float(np.std(fx, ddof=1)) if fx.size > 1 else math.nan
        u_spread = float(np.std(u0, ddof=1)) if u0.size > 1 else math.nan
        out.append(
            f"{lead} {fx.size} of {len(sel)} | {fx.mean():+.3f} "
            f"({pct.mean():+.4f} %) | {spread:.3f} | {_rms(fxs):.3f} | "
            f"{spread / _rms(fxs):.2f} | {spread / _rms(_stats(sel, SHARES[0])):.2f} | "
            f"{_rms(zf):.2f}, {np.abs(zf).max():.1f} | {u0.mean():+.3f} | {u_spread:.3f} | "
            f"{_rms(u0s):.3f} | {u_spread / _rms(u0s):.2f} | "
            f"{_rms(zu):.2f}, {np.abs(zu).max():.1f} | "
            + (f"{_rms(zt):.2f}, {np.abs(zt).max():.1f} |" if zt.size else "- |")
            + (f" {np.abs(zr).max():.1f} |" if zr.size else " - |")
            + _ratio(spread, _stats(sel, "fx_bound_px"))
            + _ratio(u_spread, _stats(sel, "u0_bound_px"))
            + _iid_ratios(spread, u_spread, sel)
            + _at_draw_ratios(spread, u_spread, sel)
            + " {:.3g}, {:.3g}, {:.3g}, {:.3g} |".format(*(_mean(sel, k) for k in SHARES))
            + _widened_z(sel)
            + _recommended_z(sel)
        )
    return out


def summary(rows: list[dict], witness: list[dict], args) -> str:
    """summary.md: per lens, tilt span and model, the errors, sigmas and z; the witness."""
    spans = " ".join(f"{x:g}" for x in args.tilt_span_deg)
    if args.rows_px is None:
        row_words = f"the row {args.row_offset_px:g} px off at most (unstated)"
    else:
        stated = "stated" if args.state_row else "unstated"
        row_words = f"the row {', '.join(f'{r:g}' for r in args.rows_px)} px off ({stated})"
    if args.summarise is not None:
        files = ", ".join(f"`{Path(f).parent.name}/{Path(f).name}`" for f in args.summarise)
        return (
            "\n".join(
                [
                    f"The rows of {files} (`benchmarks/head.py --summarise`: the runs' commands "
                    "and conditions are stated with the region), per lens, data, tilt span and "
                    "model. Spreads are over the rms of the seeds' sigmas and bounds (the spread "
                    "expected where they differ between seeds); recommended: the answer of "
                    "record (`linecal.recommend`) in its own sigmas.",
                    *table(rows, args),
                ]
            )
            + "\n"
        )
    out = [
        f"{args.kind} sessions (`benchmarks/head.py {command(args)}`): tilt readings over "
        f"+-{spans.replace(' ', ', +-')} deg, the "
        f"reading's zero, the camera's pitch and roll each uniform in +-{args.angle_deg:g} "
        f"deg, {row_words}, {offset_words(args)}{board_words(args)}{turntable_words(args)}, "
        + data_words(args)
        + '. "today": the same sessions without `turntable.head` (the paper\'s pan plane). '
        "Spreads are over the rms of the seeds' sigmas and bounds (the spread expected where "
        "they differ between seeds)."
        + bound_words(args)
        + (
            " The fit estimates the smooth error's Legendre amplitudes with their prior "
            "(`--estimate-shapes`: mrcal_fit systematic_pan_estimate): their uncertainty "
            "in its covariance (free sigma), none of them in the allowance (systematic)."
            if args.estimate_shapes
            else ""
        )
        + (
            " recommended: the answer of record (`linecal.recommend`: the fit with its "
            "split-half cross-validation and the paper block) in its own sigmas, of every "
            "seed, the fit converged or not, and how many are which method."
            if args.recommend
            else ""
        ),
    ]
    out += table(rows, args)
    if witness:
        out += [
            "",
            "The witness: today's model fitted to each stripe alone (a head with no offset, "
            "pitch, roll or row offset, c held at the truth 0) reads fx cos(tilt):",
            "",
            "| lens | tilt (deg) | fx bias (%) | its sigma (%) | cos(tilt) - 1 (%) |",
            "| --- | --- | --- | --- | --- |",
        ]
        for w in witness:
            out.append(
                f"| {w['lens']} | {w['tilt_deg']:+.3f} | {w['fx_bias_pct']:+.4f} | "
                f"{w['fx_sigma_pct']:.4f} | {w['cos_tilt_minus_1_pct']:+.4f} |"
            )
        for lens in args.lenses:
            sel = [w for w in witness if w["lens"] == lens]
            if sel:
                b = np.array([w["fx_bias_pct"] for w in sel])
                c = np.array([w["cos_tilt_minus_1_pct"] for w in sel])
                out.append(
                    f"\n{lens}: mean bias over the stripes {b.mean():+.4f} % (cos(tilt) - 1: "
                    f"{c.mean():+.4f} %), stripe to stripe {b.max() - b.min():.4f} % "
                    f"({c.max() - c.min():.4f} %)."
                )
    return "\n".join(out) + "\n"


def write_csv(path: Path, rows: list[dict]) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        w.writerows(rows)


def parser() -> argparse.ArgumentParser:
    """The benchmark's options (`parser().parse_args([...])`: its defaults, for a test)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lenses", nargs="+", default=["08mm", "16mm"])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--tilt-span-deg", type=float, nargs="+", default=[0.0, 2.0, 5.0])
    ap.add_argument("--angle-deg", type=float, default=0.5)
    ap.add_argument("--row-offset-px", type=float, default=10.0, help="drawn in +-this")
    ap.add_argument("--rows-px", type=float, nargs="+", default=None, help="fixed row offsets")
    ap.add_argument("--state-row", action="store_true", help="state --rows-px in session.yaml")
    ap.add_argument(
        "--gear", type=float, default=1.0, help="smooth pan error, in turntable.accuracy_deg"
    )
    ap.add_argument("--stride", type=int, default=None, help="pan steps per capture")
    ap.add_argument(
        "--axis-offset-mm",
        type=float,
        nargs=2,
        default=None,
        metavar=("X", "Z"),
        help="the projection centre's offset from the pan axis (head frame; default: the lens's)",
    )
    ap.add_argument(
        "--axis-offset-x-sd-mm",
        type=float,
        default=None,
        help="the projection centre's sideways offset drawn per seed, normal with this sigma",
    )
    ap.add_argument(
        "--board-yaw-sigma-deg",
        type=float,
        default=None,
        help="each stripe's board yaw drawn normal with this sigma (default: the config's)",
    )
    ap.add_argument(
        "--board-yaw-sd-deg",
        type=float,
        default=None,
        help="the board's common yaw drawn per seed, normal with this sigma (default: none)",
    )
    ap.add_argument(
        "--psi-prior-deg",
        type=float,
        default=None,
        help="mrcal_fit psi_prior_deg: the fit's board common yaw prior (default: the setting's)",
    )
    ap.add_argument(
        "--systematic", type=int, default=0, help="Legendre shapes of a systematic pan error"
    )
    ap.add_argument(
        "--whole-error",
        action="store_true",
        help="the per-capture and systematic errors share the stated accuracy_deg",
    )
    ap.add_argument(
        "--psi-flip",
        action="store_true",
        help="mrcal_fit.systematic_psi_flip: the allowance with the psi_s decision's jump",
    )
    ap.add_argument(
        "--estimate-shapes",
        action="store_true",
        help="mrcal_fit.systematic_pan_estimate: the fit estimates the smooth error's amplitudes",
    )
    ap.add_argument("--models", nargs="+", default=["head", "today"], choices=["head", "today"])
    ap.add_argument("--kind", default="pan_over_tilt", choices=head.HEADS, help="the head")
    ap.add_argument("--mount", action="store_true", help="--lenses are mounts: the joint fit")
    ap.add_argument("--stripes", type=int, default=1, help="seeds of the per-stripe witness")
    ap.add_argument(
        "--rendered", type=int, default=0, help="seeds also rendered through the edge stage"
    )
    ap.add_argument("--first-seed", type=int, default=1, help="the seeds from this one on")
    ap.add_argument(
        "--recommend",
        action="store_true",
        help="the answer of record too (the fit's cross-validation and the paper block)",
    )
    ap.add_argument(
        "--summarise",
        type=Path,
        nargs="+",
        default=None,
        help="sessions.csv files of earlier runs to summarise together (no fits)",
    )
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    ap.add_argument("--out", type=Path, default=None, help="results/benchmarks/REGION")
    ap.add_argument("--doc", type=Path, default=None, help="page whose marked section to write")
    ap.add_argument("--region", default=DOC_REGION, choices=docpages.HEAD_REGIONS)
    return ap


def read_csv(path: Path) -> list[dict]:
    """sessions.csv's rows as `write_csv` wrote them: numbers as floats, True/False as
    bools, empty cells left out."""

    def value(v: str):
        if v in ("True", "False"):
            return v == "True"
        try:
            return float(v)
        except ValueError:
            return v

    with path.open(newline="") as f:
        return [
            {k: value(v) if k != "row" else v for k, v in r.items() if v != ""}
            for r in csv.DictReader(f)
        ]


def main(argv: list[str] | None = None) -> int:
    ap = parser()
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    args.out = args.out or ROOT / "results" / "benchmarks" / args.region
    rows, witness = [], []
    if args.summarise is not None:  # the summary of earlier runs' sessions.csv
        rows = [r for path in args.summarise for r in read_csv(path)]
        args.lenses = list(dict.fromkeys(r["lens"] for r in rows))
        args.tilt_span_deg = sorted({float(r["true_tilt_span_deg"]) for r in rows})
        text = summary(rows, witness, args)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "summary.md").write_text(text)
        print(text)
        if args.doc is not None:
            docpages.write_block(args.doc, args.region, text)
        return 0
    simulation = linecal_config.load_config(args.config)["simulation"]
    first = args.first_seed
    plan = [(s, False) for s in range(first, first + args.seeds)]
    plan += [(s, True) for s in range(first, first + args.rendered)]
    for lens in args.lenses:
        for span, row, (seed, rendered) in itertools.product(
            args.tilt_span_deg, args.rows_px or [None], plan
        ):
            if args.mount:
                rows += run_mount(simulation, lens, seed, args, span)
            else:
                rows += run_session(simulation, lens, seed, args, span, row, rendered)
            print(
                f"{lens} +-{span:g} deg row {rows[-1]['row']} seed {seed}"
                + (" rendered: " if rendered else ": ")
                + ", ".join(
                    f"{r['model']} fx {r.get('fx_err_px', math.nan):+.2f} px "
                    f"(z {r.get('fx_z', math.nan):+.1f})"
                    for r in rows[-(1 if args.mount else len(args.models)) :]
                ),
                flush=True,
            )
        for seed in range(1, args.stripes + 1):
            witness += stripe_witness(simulation, lens, seed, max(args.tilt_span_deg))
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "sessions.csv", rows)
    if witness:
        write_csv(args.out / "stripes.csv", witness)
    text = summary(rows, witness, args)
    (args.out / "summary.md").write_text(text)
    print(text)
    if args.doc is not None:
        docpages.write_block(args.doc, args.region, text)
    return 0


if __name__ == "__main__":
    from benchmarks import one_blas_thread

    one_blas_thread()  # as the workflow's jobs: one BLAS thread
    raise SystemExit(main())
