"""The intrinsics' covariance of a fit, as the fit writes it and the hand-over reads it.

    doc = fit_covariance_doc(fit, intrinsic_names(fit.lensmodel), sha256_of_mrcal_yaml, 3)
    write_fit_covariance(out, fit, lensmodel, "mrcal.yaml", shapes, prov)   # at fit time
    cov = stated_covariance(names, stated_sigmas, doc["covariance_free"], responses)

fit_mrcal (linecal.workflow.steps) and mount_fit (linecal.workflow.mounts) write
`intrinsics_covariance.json` (`FIT_COVARIANCE`) beside the fit's result: the
fit's own covariance of the intrinsics (`covariance_free`) and its linear
response to each of the smooth systematic turntable errors whose sizes the
stated fx and u0 sigmas hold (`systematic_responses`, Legendre P1..Pk of
turntable.accuracy_deg; `linefit.fit.systematic_pan_sigma` takes their fx and u0
norms). The hand-over (linecal.tools.handover) makes the stated covariance from
them and the stated sigmas (`stated_covariance`), as a refit of the fit's inputs
would (`handover.with_refit_covariance`). Imports neither the workflow nor the
hand-over (both import it).
"""

from __future__ import annotations

import json

import numpy as np

from linecal import fileio, provenance

# the fit's covariance, written at fit time beside mrcal.yaml (a session: the stage
# table's fit_mrcal output) or a mount's calibration.yaml (rule mount_fit)
FIT_COVARIANCE = "intrinsics_covariance.json"
FIT_COVARIANCE_FORMAT = 1


def _lensmodels() -> dict:
    from linecal.linefit.settings import LENSMODELS  # linefit (and mrcal) only when used

    return LENSMODELS


def intrinsic_names(lensmodel: str) -> tuple[str, ...]:
    """fx, u0 and the distortion coefficients of `lensmodel` (linefit.LENSMODELS)."""
    return ("fx", "u0", *_lensmodels()[lensmodel][1])


def fit_covariance_doc(fit, names, fit_sha256: str, shapes: int) -> dict:
    """intrinsics_covariance.json's contents (`FIT_COVARIANCE`) of a fit (a session's
    LineFit or a mount's MountFit, converged or not) over the intrinsics `names`:
    the fit's covariance (`covariance_free`, 0 where a name is held) and its linear
    response to each of the `shapes` systematic turntable errors (`systematic_responses`:
    none for a mount), from which `stated_covariance` makes the stated one;
    `fit_sha256` the file the fit's result is in (mrcal.yaml, a mount's
    calibration.yaml): what ties the two."""
    doc = {"format": FIT_COVARIANCE_FORMAT, "fit_sha256": fit_sha256, "names": list(names)}
    if fit is None or not fit.converged:
        why = "the fit gave no result" if fit is None else f"not converged: {fit.message}"
        return {**doc, "converged": False, "message": why}
    cov_free = free_covariance(fit, names)
    resp = fit_responses(fit, names, shapes)
    return fileio.to_plain(
        {
            **doc,
            "converged": True,
            "units": ["px" if n in ("fx", "u0") else "1" for n in names],
            "values": [float(fit.values[n]) for n in names],
            "covariance_free": cov_free,
            "systematic_pan_shapes": int(resp.shape[0]),
            "systematic_responses": resp,
        }
    )


def write_fit_covariance(path, fit, lensmodel: str, fit_file, shapes: int, prov) -> None:
    """intrinsics_covariance.json (`fit_covariance_doc` over `intrinsic_names(lensmodel)`)
    beside `fit_file` (mrcal.yaml or a mount's calibration.yaml, already written), with
    its provenance `prov` (the fit's) in a sidecar."""
    doc = fit_covariance_doc(
        fit, intrinsic_names(lensmodel), provenance.sha256_file(fit_file), shapes
    )
    fileio.write_text_atomic(path, json.dumps(doc, indent=1) + "\n")
    provenance.write_sidecar(path, prov)


def systematic_responses(problem, lay, state, shapes: int) -> np.ndarray:
    """(shapes, n_globals): `linefit.fit.systematic_pan_responses`, the fit's linear
    response to Legendre P1..P`shapes` of the pan reading with turntable.accuracy_deg at
    its ends (whose fx and u0 entries' norms are `systematic_pan_sigma`)."""
    from linecal.linefit.fit import systematic_pan_responses  # linefit (mrcal) only when used

    return systematic_pan_responses(problem, lay, state, shapes)


def pan_error_responses(problem, lay, state, errors_deg) -> np.ndarray:
    """(len(errors_deg), n_globals): the fit's linear response (one Gauss-Newton step from
    `state`, the unperturbed step subtracted) to each pan-reading error (deg, one value
    per observation) added to the readings (`linefit.observability.pan_error_responses`)."""
    from linecal.linefit.observability import pan_error_responses as responses  # lazy: mrcal

    return responses(problem, lay, state, errors_deg)


def stated_covariance(names, sigmas, cov_free: np.ndarray, responses: np.ndarray) -> np.ndarray:
    """The covariance whose diagonal is the stated sigmas^2: the fit's covariance, plus the
    systematic responses' outer products (`responses`: (k, len(names))), plus on the
    diagonal whatever of a stated variance neither covers (correlations unknown)."""
    cov = np.array(cov_free, dtype=float)
    if responses.size:
        cov = cov + responses.T @ responses
    gap = np.maximum(np.asarray(sigmas, dtype=float) ** 2 - np.diag(cov), 0.0)
    return cov + np.diag(gap)


def fit_covariance(fit, names, sigmas, shapes: int) -> tuple[np.ndarray, np.ndarray]:
    """(stated, free) covariance of the intrinsics `names` of a fit: `free` its
    covariance (0 for a held name), `stated` that plus the response to a smooth
    systematic turntable error (a session's LineFit with its problem; `shapes`
    Legendre terms) plus the rest of `sigmas`^2 on the diagonal (`stated_covariance`)."""
    cov_free = free_covariance(fit, names)
    resp = fit_responses(fit, names, shapes)
    return stated_covariance(names, sigmas, cov_free, resp), cov_free


def free_covariance(fit, names) -> np.ndarray:
    """The fit's own covariance of the intrinsics `names` (0 for a held name)."""
    free = list(fit.free_names)
    idx = [free.index(n) if n in free else None for n in names]
    cov_free = np.zeros((len(idx), len(idx)))
    for a, i in enumerate(idx):
        for b, j in enumerate(idx):
            if i is not None and j is not None:
                cov_free[a, b] = fit.covariance[i, j]
    return cov_free


def fit_responses(fit, names, shapes: int) -> np.ndarray:
    """(k, len(names)): `systematic_responses` of a session's fit on `names` (k = 0 for
    a fit without its problem, a mount's)."""
    resp = np.zeros((0, len(names)))
    if getattr(fit, "problem", None) is not None and fit.state is not None:
        full = getattr(fit, "systematic_pan_responses", None)  # the fit's own, when taken
        if full is None or len(full) != shapes:
            full = systematic_responses(fit.problem, fit.layout, fit.state, shapes)
        gi = fit.problem.global_index
        resp = full[:, [gi[n] for n in names]] if full.size else resp
    return resp
