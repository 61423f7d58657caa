"""Hand-over: a calibration as the machine that measures with the camera reads it.

    cal = load("results/sessions/synthetic/16mm/s01")   # or its calibration.yaml,
                                                        # or results/mounts/<id>/
    cal.angle(u_px)          # (...,) deg: the ray seen at pixel u (eq. 15 inverted)
    cal.pixel(angle_deg)     # (...,) px: where a ray at that angle lands (eq. 15)
    cal.sigma_angle(u_px)    # (...,) deg: 1-sigma of angle(u) from the intrinsics' covariance
    cal = with_refit_covariance(cal)        # the full covariance, from the fit's own inputs
    write_exports(cal, "results/sessions/synthetic/16mm/s01/handover")

Angles are in the camera frame's pan plane: from the optical axis (z) toward
+x, the direction of +u, so angle = atan(x), x = Xc / Zc (eq. 15's x), and
pixels are 0-based with pixel centres at integers (mrcal's convention). The
projection is mrcal's own (`mrcal.project` / `mrcal.unproject` on the
`(lensmodel, intrinsics)` pair camera.cameramodel holds): these functions add
only the line's conventions and the uncertainty.

The exports (`write_exports`, `linecal-export`):

- `pixel_to_angle.vnl`: u_px, angle_deg, sigma_deg at every pixel centre;
- `resample_lut.vnl`: for each pixel u_ideal_px of the ideal pinhole line (focal
  length fx, centre u0, no distortion: u_ideal = u0 + fx tan(angle)) the pixel
  u_source_px of the calibrated line that sees the same ray; `inside` 0 where it
  falls off the sensor. Resampling a capture to the pinhole line is
  `np.interp(u_source_px, np.arange(pixels), row)`;
- `opencv.yaml`: cv2.FileStorage's YAML: camera_matrix (fx, 0, u0; 0, fx, 0; 0, 0, 1),
  distortion_coefficients in OpenCV's order (k1, k2, p1, p2[, k3, k4, k5, k6]: the
  tail of mrcal's OPENCVn vector, the same order), image_width, image_height (1);
  cv2.projectPoints of (x, 0, 1) gives u;
- `covariance.json`: the covariance of the free intrinsics (names, values, sigmas,
  `covariance` as stated, `covariance_free` the fit's alone), how it was obtained.

The covariance: calibration.yaml states 1-sigma values but no correlations.
`load` reads `handover/covariance.json` beside calibration.yaml where an export
wrote one for this very calibration.yaml (its sha256); else the fit's own
`intrinsics_covariance.json` (`FIT_COVARIANCE`: written by fit_mrcal beside
mrcal.yaml, by mount_fit beside a mount's calibration.yaml; `fit_covariance_doc`)
where it belongs to the fit the calibration recommends (the sha256 of that
mrcal.yaml, or of the mount's calibration.yaml); else it takes the stated
sigmas as a diagonal covariance (`covariance_source` says so: sigma_angle then
ignores the strong fx-u0-k correlations and is only a rough guide).
`with_refit_covariance` recomputes the full covariance by refitting the
observations the fit's provenance names (checked by their sha256; the refit must
reproduce the recorded intrinsics) with the recorded settings. Either way the
stated covariance is the fit's covariance plus the linear response to a smooth
systematic turntable error (the share the fit states in fx_sigma_px), the rest
of a stated sigma not in it (a held global's share, a widening by `recommend`)
added on the diagonal (`stated_covariance`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from linecal import fileio, provenance, session, vnlog
from linecal.errors import LinecalError
from linecal.tools.fitcovariance import (  # noqa: F401 (re-exported: handover's API)
    FIT_COVARIANCE,
    FIT_COVARIANCE_FORMAT,
    _lensmodels,
    fit_covariance,
    fit_covariance_doc,
    fit_responses,
    free_covariance,
    intrinsic_names,
    pan_error_responses,
    stated_covariance,
    systematic_responses,
    write_fit_covariance,
)

FILES = {
    "table": "pixel_to_angle.vnl",
    "lut": "resample_lut.vnl",
    "opencv": "opencv.yaml",
    "covariance": "covariance.json",
}
EXPORT_DIR = "handover"  # beside calibration.yaml, unless told otherwise
COVARIANCE_FORMAT = 1
# where a refit must land: fx and u0 as recorded, relatively (a solve on other BLAS
# threads ends within its tolerance, ~0.01 sigma; the same machine: bit for bit)
REFIT_RTOL = 1e-6


def sha256(path) -> str:
    """The file's SHA-256 as provenance records it."""
    return provenance.sha256_file(Path(path))


@dataclass(frozen=True)
class LineCalibration:
    """One calibration (a session's recommended result, or a mount's joint fit) for use.

    lensmodel, intrinsics: mrcal's pair (the full vector; fy = fx, cy = 0 on a line);
    names: the free intrinsics the covariance is over (`intrinsic_names`), values
    and sigmas in their units (px, 1); covariance (len(names),)*2.
    """

    path: str  # calibration.yaml
    kind: str  # session | mount
    name: str  # the session path or the mount id
    lens: str
    method: str  # the recommended method (mount: mrcal)
    lensmodel: str
    intrinsics: tuple[float, ...]
    pixels: int
    names: tuple[str, ...]
    values: tuple[float, ...]
    sigmas: tuple[float, ...]
    covariance: np.ndarray = field(repr=False)
    covariance_source: str = "diagonal"  # diagonal | fit | refit | covariance.json
    covariance_free: np.ndarray | None = field(default=None, repr=False)
    sha256: str = ""  # of calibration.yaml

    @property
    def fx_px(self) -> float:
        return self.values[0]

    @property
    def u0_px(self) -> float:
        return self.values[1]

    def _intr(self) -> np.ndarray:
        return np.asarray(self.intrinsics, dtype=float)

    def angle(self, u_px):
        """(...,) deg: the angle from the optical axis of the ray seen at pixel u."""
        import mrcal

        u = np.asarray(u_px, dtype=float)
        q = np.stack([u, np.zeros_like(u)], axis=-1)
        v = mrcal.unproject(q, self.lensmodel, self._intr())
        out = np.degrees(np.arctan2(v[..., 0], v[..., 2]))
        return float(out) if out.ndim == 0 else out

    def pixel(self, angle_deg):
        """(...,) px: the pixel u a ray at `angle_deg` from the optical axis lands on."""
        import mrcal

        a = np.radians(np.asarray(angle_deg, dtype=float))
        p = np.stack([np.sin(a), np.zeros_like(a), np.cos(a)], axis=-1)
        out = mrcal.project(p, self.lensmodel, self._intr())[..., 0]
        return float(out) if out.ndim == 0 else out

    def angle_gradient(self, u_px) -> np.ndarray:
        """(N, len(names)): d angle(u) / d (names), rad per unit, at fixed pixels u.

        The ray at a fixed u moves with the intrinsics: dx/dp = -(du/dp) / (du/dx)
        (implicit differentiation of eq. 15), d angle = dx / (1 + x^2)."""
        import mrcal

        from linecal.linefit.result import intrinsics_gradient

        u = np.atleast_1d(np.asarray(u_px, dtype=float))
        x = np.tan(np.radians(np.atleast_1d(self.angle(u))))
        p = np.stack([x, np.zeros_like(x), np.ones_like(x)], axis=1)
        _, dq_dp, dq_di = mrcal.project(p, self.lensmodel, self._intr(), get_gradients=True)
        du = intrinsics_gradient(self.lensmodel, dq_di[:, 0, :], self.names)
        dx = -du / dq_dp[:, 0, 0:1]
        return dx / (1.0 + x * x)[:, None]

    def sigma_angle(self, u_px):
        """(...,) deg: 1-sigma of angle(u) from the intrinsics' covariance (first order)."""
        shape = np.shape(u_px)
        g = self.angle_gradient(u_px)
        var = np.einsum("ij,jk,ik->i", g, self.covariance, g)
        out = np.degrees(np.sqrt(np.maximum(var, 0.0))).reshape(shape)
        return float(out) if out.ndim == 0 else out

    def camera_matrix(self) -> np.ndarray:
        """(3, 3) OpenCV's camera matrix: fx, fy on the diagonal, (cx, cy) = (u0, 0)."""
        fx, fy, cx, cy = self.intrinsics[:4]
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def distortion(self) -> np.ndarray:
        """OpenCV's distortion vector (k1, k2, p1, p2[, k3, k4, k5, k6]): mrcal's tail."""
        return np.asarray(self.intrinsics[4:], dtype=float)


def calibration_file(path) -> Path:
    """calibration.yaml itself, or the one in the folder `path`."""
    p = Path(path)
    if p.is_dir():
        p = p / "calibration.yaml"
    if not p.is_file():
        raise LinecalError(
            p,
            "no calibration.yaml here",
            "pass a session's or a mount's results folder (results/sessions/<path>, "
            "results/mounts/<id>) or its calibration.yaml, after `make run`",
        )
    return p


def _floats(path, block: dict, keys, where: str) -> tuple[float, ...]:
    from linecal.record import finite, required

    return tuple(finite(path, f"{where}{k}", required(path, block, k, where)) for k in keys)


def _block_keys(names) -> tuple[list[str], list[str]]:
    """A result block's keys of each intrinsic and of its sigma (fx_px, fx_sigma_px; k1,
    k1_sigma)."""
    values = [{"fx": "fx_px", "u0": "u0_px"}.get(n, n) for n in names]
    return values, [
        f"{k.removesuffix('_px')}_sigma_px" if k.endswith("_px") else f"{k}_sigma" for k in values
    ]


def _sigmas(path, block: dict, keys, where: str) -> tuple[float, ...]:
    """Each key's sigma, 0 for a held coefficient (its sigma null: it is not free, and its
    effect on fx and u0 is in their stated sigmas)."""
    from linecal.record import finite

    return tuple(
        0.0 if block.get(k) is None else finite(path, f"{where}{k}", block[k]) for k in keys
    )


def _session_calibration(path: Path, doc: dict) -> dict:
    """The recommended result of a session's calibration.yaml (`doc`, as read), as
    LineCalibration fields."""
    from linecal.record import calibration_of

    cal = calibration_of(doc, path)
    rec = cal.recommended
    if rec.get("method") not in ("mrcal", "paper"):
        raise LinecalError(
            path,
            f"no method is recommended ({rec.get('reason', 'no recommended block')})",
            "hand over only a calibration with a recommended result: see its certificate "
            "and recapture the session",
        )
    lensmodel = str(rec.get("lensmodel", "LENSMODEL_OPENCV4"))
    if lensmodel not in _lensmodels():
        raise LinecalError(path, f"recommended.lensmodel {lensmodel!r} is not known", "rerun")
    names = intrinsic_names(lensmodel)
    keys, sigma_keys = _block_keys(names)
    values = _floats(path, rec, keys, "recommended.")
    sigmas = _sigmas(path, rec, sigma_keys, "recommended.")
    return {
        "kind": "session",
        "name": cal.session_path,
        "lens": cal.lens,
        "method": str(rec["method"]),
        "lensmodel": lensmodel,
        "pixels": cal.pixels,
        "names": names,
        "values": values,
        "sigmas": sigmas,
    }


def _mount_calibration(path: Path, doc: dict) -> dict:
    """A mount's joint fit (results/mounts/<id>/calibration.yaml) as LineCalibration fields."""
    from linecal.record import finite, required

    block = required(path, doc, "mrcal")
    lensmodel = str(required(path, block, "lensmodel", "mrcal."))
    if lensmodel not in _lensmodels() or block.get("converged") is not True:
        raise LinecalError(path, "the mount's joint fit has no result", "see its log; rerun")
    names = intrinsic_names(lensmodel)
    keys, sigma_keys = _block_keys(names)
    values = _floats(path, block, keys, "")
    sigmas = _sigmas(path, block, sigma_keys, "mrcal.")
    sensor = required(path, doc, "sensor")
    return {
        "kind": "mount",
        "name": str(required(path, doc, "mount").get("id")),
        "lens": str(required(path, doc, "lens")),
        "method": "mrcal",
        "lensmodel": lensmodel,
        "pixels": int(finite(path, "sensor.pixels", required(path, sensor, "pixels", "sensor."))),
        "names": names,
        "values": values,
        "sigmas": sigmas,
    }


def full_intrinsics(lensmodel: str, names, values) -> tuple[float, ...]:
    """mrcal's intrinsics vector of a line camera: fx = fy, cx = u0, cy = 0, p1 = p2 = 0,
    the distortion coefficients at their LENSMODELS index."""
    n, index = _lensmodels()[lensmodel]
    v = dict(zip(names, values, strict=True))
    out = np.zeros(n)
    out[0] = out[1] = v["fx"]
    out[2] = v["u0"]
    for k, i in index.items():
        out[i] = v.get(k, 0.0)
    return tuple(float(x) for x in out)


def load(path, exported: bool = True) -> LineCalibration:
    """A calibration for use: `path` a calibration.yaml or its folder (a session's or a
    mount's). Its covariance: `handover/covariance.json` when an export of this very
    file is there (and `exported`), else its fit's intrinsics_covariance.json, else the
    stated sigmas as a diagonal (`covariance_source`)."""
    p = calibration_file(path)
    doc = session.read_result_yaml(p, "calibration.yaml")
    fields = _mount_calibration(p, doc) if "recommended" not in doc else None
    fields = fields or _session_calibration(p, doc)
    fields["intrinsics"] = full_intrinsics(fields["lensmodel"], fields["names"], fields["values"])
    sig = np.asarray(fields["sigmas"])
    cal = LineCalibration(path=str(p), covariance=np.diag(sig * sig), sha256=sha256(p), **fields)
    saved = p.parent / EXPORT_DIR / FILES["covariance"]
    if exported and saved.is_file():
        cal = with_saved_covariance(cal, saved)
    if cal.covariance_source == "diagonal":
        cal = with_fit_covariance(cal, doc)
    return cal


def _recorded_fit_sha256(cal: LineCalibration, doc: dict) -> str | None:
    """The sha256 of the fit a calibration stands on: a mount's calibration.yaml is the
    fit; a session's names its mrcal.yaml in its provenance (input `mrcal`)."""
    if cal.kind == "mount":
        return cal.sha256
    for row in (doc.get("provenance") or {}).get("inputs") or []:
        if isinstance(row, dict) and row.get("name") == "mrcal":
            return row.get("sha256")
    return None


def with_fit_covariance(cal: LineCalibration, doc: dict | None = None) -> LineCalibration:
    """`cal` with the full covariance of its fit's intrinsics_covariance.json (beside its
    calibration.yaml) where that file belongs to the fit `cal` recommends (its
    `fit_sha256`, the fit converged, the same names and values); `cal` unchanged
    otherwise (a paper result, an older run without the file). `doc`: calibration.yaml
    as read (read again when not given)."""
    path = Path(cal.path).parent / FIT_COVARIANCE
    if cal.method != "mrcal" or not path.is_file():
        return cal
    if doc is None:
        doc = session.read_result_yaml(Path(cal.path), "calibration.yaml")
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return cal
    if (
        not isinstance(saved, dict)
        or saved.get("format") != FIT_COVARIANCE_FORMAT
        or saved.get("converged") is not True
        or saved.get("fit_sha256") != _recorded_fit_sha256(cal, doc)
        or tuple(saved.get("names", ())) != cal.names
        or not np.allclose(saved.get("values"), cal.values, rtol=1e-12, atol=0.0)
    ):
        return cal
    cov_free = np.asarray(saved["covariance_free"], dtype=float)
    resp = np.asarray(saved["systematic_responses"], dtype=float).reshape(-1, len(cal.names))
    return replace(
        cal,
        covariance=stated_covariance(cal.names, cal.sigmas, cov_free, resp),
        covariance_free=cov_free,
        covariance_source="fit",
    )


def load_with_covariance(path, refit: bool = True) -> LineCalibration:
    """`load`, then, where neither an exported covariance.json nor the fit's
    intrinsics_covariance.json was found and `refit`, the full covariance by
    `with_refit_covariance` (tens of seconds per session)."""
    cal = load(path)
    if refit and cal.covariance_source == "diagonal":
        cal = with_refit_covariance(cal)
    return cal


def with_saved_covariance(cal: LineCalibration, json_path) -> LineCalibration:
    """`cal` with the covariance of a covariance.json written for the same calibration.yaml
    (its sha256); `cal` unchanged where it was written for another."""
    doc = json.loads(Path(json_path).read_text())
    if doc.get("calibration_sha256") != cal.sha256 or tuple(doc.get("names", ())) != cal.names:
        return cal
    cov = np.asarray(doc["covariance"], dtype=float)
    free = doc.get("covariance_free")
    return replace(
        cal,
        covariance=cov,
        covariance_free=None if free is None else np.asarray(free, dtype=float),
        covariance_source="covariance.json",
    )


# --- the refit: the full covariance from the fit's own inputs -------------------------


def _resolve(recorded: str, sha: str, near: Path) -> Path:
    """A provenance path (as the workflow ran it: relative to its working folder) found
    from the working folder or any folder above `near`, its sha256 as recorded."""
    rec = Path(recorded)
    candidates = [rec] if rec.is_absolute() else [Path.cwd() / rec]
    candidates += [] if rec.is_absolute() else [d / rec for d in near.resolve().parents]
    for c in candidates:
        if c.is_file():
            if sha256(c) != sha:
                raise LinecalError(
                    c,
                    "is not the file the fit read (its sha256 differs from the provenance's)",
                    "rerun the workflow (make run), then export again",
                )
            return c
    raise LinecalError(
        rec,
        "the fit's input is not found (from here or above the calibration's folder)",
        "run linecal-export from the folder the workflow ran in",
    )


def _inputs(prov: dict, name: str, near: Path) -> list[Path]:
    """The provenance inputs `name` or `name[i]`, in order, resolved."""
    rows = [
        r for r in prov.get("inputs", []) if r["name"] == name or r["name"].startswith(name + "[")
    ]
    return [_resolve(r["path"], r["sha256"], near) for r in rows]


def provenance_of(path: Path) -> dict:
    import yaml

    doc = yaml.safe_load(path.read_text())
    if not isinstance(doc, dict) or not isinstance(doc.get("provenance"), dict):
        raise LinecalError(path, "no provenance block", "rerun the workflow, then export again")
    return doc["provenance"]


def _check_refit(cal: LineCalibration, fit_values: dict, where: Path) -> None:
    for n in ("fx", "u0"):
        got, want = fit_values[n], cal.values[cal.names.index(n)]
        if not math.isclose(got, want, rel_tol=REFIT_RTOL, abs_tol=1e-9):
            raise LinecalError(
                where,
                f"the refit does not reproduce the recorded {n} ({got!r} against {want!r})",
                "rerun the workflow with this software (make run), then export again",
            )


def with_refit_covariance(cal: LineCalibration) -> LineCalibration:
    """`cal` with its full covariance from a refit of the fit's own inputs (the
    provenance of mrcal.yaml beside a session's calibration.yaml, or of a mount's
    calibration.yaml), as the module docstring says. A paper result (no fit) keeps
    its diagonal. Takes as long as the fit (tens of seconds per session)."""
    from linecal import config, linefit
    from linecal.workflow.steps import read_observations

    path = Path(cal.path)
    if cal.method != "mrcal":
        return cal
    source = path if cal.kind == "mount" else path.parent / "mrcal.yaml"
    prov = provenance_of(source)
    fs = config.settings(
        linefit.FitSettings, (prov.get("config") or {}).get("mrcal_fit"), "mrcal_fit"
    )
    metas = [session.read_session_meta(y) for y in _inputs(prov, "session_yaml", path)]
    obs = [read_observations(o) for o in _inputs(prov, "observations", path)]
    if not metas or len(metas) != len(obs):
        raise LinecalError(source, "its provenance names no observations", "rerun the workflow")
    if cal.kind == "mount":
        fit = linefit.fit_mount(list(zip(obs, metas, strict=True)), fs)
    else:
        fit = linefit.fit_session(obs[0], metas[0], fs, None)
    _check_refit(cal, fit.values, source)
    missing = [
        n for n, s in zip(cal.names, cal.sigmas, strict=True) if n not in fit.free_names and s > 0
    ]
    if missing:
        raise LinecalError(source, f"the refit holds {missing} the file states sigmas of", "rerun")
    cov, cov_free = fit_covariance(fit, cal.names, cal.sigmas, fs.systematic_pan_shapes)
    return replace(cal, covariance=cov, covariance_free=cov_free, covariance_source="refit")


# --- the exports ----------------------------------------------------------------------


def pixel_to_angle(cal: LineCalibration) -> dict[str, np.ndarray]:
    """{u_px, angle_deg, sigma_deg} at every pixel centre 0 .. pixels - 1."""
    u = np.arange(cal.pixels, dtype=float)
    return {"u_px": u, "angle_deg": cal.angle(u), "sigma_deg": cal.sigma_angle(u)}


def resample_lut(cal: LineCalibration) -> dict[str, np.ndarray]:
    """{u_ideal_px, u_source_px, inside}: the calibrated pixel that sees the ray of each
    pixel of the ideal pinhole line u_ideal = u0 + fx tan(angle) (same fx, u0, pixels)."""
    u = np.arange(cal.pixels, dtype=float)
    source = cal.pixel(np.degrees(np.arctan((u - cal.u0_px) / cal.fx_px)))
    inside = (source >= -0.5) & (source <= cal.pixels - 0.5)
    return {"u_ideal_px": u, "u_source_px": source, "inside": inside.astype(np.int64)}


def covariance_doc(cal: LineCalibration) -> dict:
    """covariance.json's contents."""
    sig = np.sqrt(np.diag(cal.covariance))
    corr = cal.covariance / np.outer(np.where(sig > 0, sig, 1), np.where(sig > 0, sig, 1))
    how = {
        "refit": "the fit refitted from its recorded inputs and settings: its covariance, "
        "plus the response to a smooth systematic turntable error, plus on the diagonal "
        "what else the stated sigmas hold",
        "fit": "the fit's covariance as it wrote it (intrinsics_covariance.json), plus "
        "the response to a smooth systematic turntable error, plus on the diagonal what "
        "else the stated sigmas hold",
        "diagonal": "the stated sigmas only: correlations unknown (run linecal-export "
        "without --no-refit for the full covariance)",
        "covariance.json": "read from an earlier export of this calibration.yaml",
    }[cal.covariance_source]
    return fileio.to_plain(
        {
            "format": COVARIANCE_FORMAT,
            "calibration": cal.path,
            "calibration_sha256": cal.sha256,
            "kind": cal.kind,
            "name": cal.name,
            "lens": cal.lens,
            "method": cal.method,
            "lensmodel": cal.lensmodel,
            "names": list(cal.names),
            "units": ["px" if n in ("fx", "u0") else "1" for n in cal.names],
            "values": list(cal.values),
            "sigmas": sig,
            "covariance": cal.covariance,
            "correlation": corr,
            "covariance_free": cal.covariance_free,
            "source": cal.covariance_source,
            "how": how,
        }
    )


def write_opencv_yaml(cal: LineCalibration, path) -> None:
    """opencv.yaml by cv2.FileStorage (readable by cv2.FileStorage(path, READ))."""
    import cv2

    with fileio.atomic_path(path, ".yaml") as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", int(cal.pixels))
        fs.write("image_height", 1)
        fs.write("camera_matrix", cal.camera_matrix())
        fs.write("distortion_coefficients", cal.distortion().reshape(1, -1))
        fs.write("lensmodel", cal.lensmodel)
        fs.write("calibration", cal.path)
        fs.writeComment(
            "linecal line camera: only u (row 0) is meaningful; distortion in OpenCV's "
            "order (k1 k2 p1 p2 [k3 k4 k5 k6])"
        )
        fs.release()


def write_exports(cal: LineCalibration, out_dir) -> dict[str, Path]:
    """The four hand-over files (FILES) into `out_dir`, each written whole or not at all;
    returns {key: path}."""
    out = Path(out_dir)
    table, lut = pixel_to_angle(cal), resample_lut(cal)
    head = [f"linecal hand-over of {cal.kind} {cal.name} ({cal.path}, sha256 {cal.sha256})"]
    cov_note = f"sigma_deg from the covariance: {cal.covariance_source}"
    texts = {
        "table": vnlog.format_table(
            table,
            formats={"u_px": "%.0f", "angle_deg": "%.10f", "sigma_deg": "%.4e"},
            comments=[*head, "angle from the optical axis toward +u, deg", cov_note],
        ),
        "lut": vnlog.format_table(
            lut,
            formats={"u_ideal_px": "%.0f", "u_source_px": "%.6f", "inside": "%d"},
            comments=[
                *head,
                f"ideal pinhole line: u_ideal = {cal.u0_px!r} + {cal.fx_px!r} tan(angle)",
                "resample: out[u_ideal] = interpolate(row, u_source)",
            ],
        ),
        "covariance": json.dumps(covariance_doc(cal), indent=1) + "\n",
    }
    paths = {k: out / FILES[k] for k in FILES}
    for key, text in texts.items():
        fileio.write_text_atomic(paths[key], text)
    write_opencv_yaml(cal, paths["opencv"])
    return paths


def export_paths(folder) -> dict[str, Path]:
    """{FILES key: path} of the hand-over files in `folder` (a results folder's
    `EXPORT_DIR`, as the workflow writes them)."""
    return {key: Path(folder) / EXPORT_DIR / name for key, name in FILES.items()}


def write_workflow_exports(entries) -> None:
    """The hand-over files of each calibration, one after another in one process (rules
    handover and handover_mount): each entry maps `calibration` (its
    calibration.yaml), `intrinsics_covariance` (its fit's) and `outputs` ({FILES key:
    path}, `export_paths` of its folder). No refit: the covariance is the fit's file's
    (`with_fit_covariance`), the stated sigmas as a diagonal for a paper result. Each
    file gets a provenance sidecar (both inputs)."""
    import logging

    from linecal.workflow import failure

    log = logging.getLogger(__name__)
    for entry in entries:
        outputs = {k: Path(v) for k, v in dict(entry["outputs"]).items()}
        folder = outputs["table"].parent
        if outputs != {k: folder / name for k, name in FILES.items()}:
            raise LinecalError(
                folder,
                "the hand-over's outputs are not its FILES in one folder",
                "declare the rule's outputs with handover.export_paths",
            )
        inputs = {
            "calibration": entry["calibration"],
            "intrinsics_covariance": entry["intrinsics_covariance"],
        }
        first = failure.read(entry["calibration"])
        if first is not None:  # a failed session's or mount's: its failure, carried
            prov = provenance.record("handover", inputs)
            for path in outputs.values():
                failure.form(path)(path, first, prov, folder.parent.name)
            log.info("%s: not exported: %s", entry["calibration"], first.sentence())
            continue
        cal = load(entry["calibration"], exported=False)
        if cal.method == "mrcal" and cal.covariance_source != "fit":
            log.warning(
                "%s: its fit's %s does not belong to it: the stated sigmas as a diagonal",
                cal.path,
                FIT_COVARIANCE,
            )
        write_exports(cal, folder)
        prov = provenance.record("handover", inputs)
        for path in outputs.values():
            provenance.write_sidecar(path, prov)
        log.info("%s %s: %s (covariance: %s)", cal.kind, cal.name, folder, cal.covariance_source)
