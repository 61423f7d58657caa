"""The mounts of the workflow: which sessions are one mount, and each mount's joint fit.

    groups = mount_groups(data_dir, sessions, synthetic_ids)   # {mount id: [session paths]}
    fit_mount(session_yamls, observations, "calibration.yaml", "camera.cameramodel",
              session_paths, settings=cfg["mrcal_fit"])

A mount is the sessions sharing `mount.id` in session.yaml (docs/session-format.md,
revision 2); its joint fit is `linecal.linefit.fit_mount` (one set of intrinsics
and one projection-centre offset for all of them). Its results go to
results/mounts/<id>/: calibration.yaml (the `mrcal` block, axis_offset_mm and its
sigmas, `sessions:` the session paths, and each session against the mount in
`mrcal.sessions`) and camera.cameramodel; the `mounts` table is
`linecal.tables.write_mounts_table`.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

from linecal import config, head, provenance, session, sessionmeta
from linecal.errors import LinecalError
from linecal.workflow import failure

LOG = logging.getLogger("linecal")


def mount_groups(
    data_dir: str | Path, sessions: Sequence[str], known: Mapping[str, str | None] | None = None
) -> dict[str, list[str]]:
    """{mount id: [session paths, sorted]} of the sessions with a `mount` block: the id
    from `known` (e.g. the synthetic sessions', whose session.yaml the run is yet to
    write), else from <data_dir>/<session>/session.yaml. Sessions without a mount, or
    whose mount block is not a mapping with a string id, are left out (their own job
    fails, naming the file); a mount of one session is a mount too."""
    known = dict(known or {})
    groups: dict[str, list[str]] = {}
    for s in sessions:
        if s in known:
            mount_id = known[s]
        else:
            try:
                # parsed once per run for the same bytes (linecal.sessionmeta)
                meta = sessionmeta.read_session_yaml(Path(data_dir) / s / "session.yaml")
            except LinecalError:
                continue  # the session fails in its own rules, naming the problem
            block = meta.get("mount")
            # a mount block of the wrong shape (`mount: 5`, a list, an id not a
            # string): the session fails in its own job, naming it (its schema check)
            mount_id = block.get("id") if isinstance(block, Mapping) else None
        if isinstance(mount_id, str) and mount_id:
            groups.setdefault(mount_id, []).append(s)
    return {k: sorted(v) for k, v in sorted(groups.items())}


def fit_mount(
    session_yamls: Sequence,
    observations: Sequence,
    out_yaml,
    out_model,
    session_paths: Sequence[str],
    settings: dict | None = None,
    turntables: Sequence | None = None,
    out_covariance=None,
):
    """results/mounts/<id>/calibration.yaml and camera.cameramodel of the joint fit of
    the sessions (their session.yaml and observations.vnl.gz, in the same order; named
    by session_paths). turntables: their turntable.vnl (default: beside session.yaml),
    read and recorded in the provenance for a pan_over_tilt head only (linecal.head).
    out_covariance: intrinsics_covariance.json, the joint fit's covariance of the
    intrinsics (linecal.tools.fitcovariance, for the hand-over).
    Returns the linefit.MountFit; None when a session's observations are a failure
    result (linecal.workflow.failure): the mount's two files are then failure results
    carrying it."""
    from linecal import linefit  # imports mrcal: only where the fit runs
    from linecal.calibration import write_cameramodel
    from linecal.workflow.steps import read_observations

    carried = next(filter(None, map(failure.read, observations)), None)
    if carried is not None:  # a session of the mount failed: the mount's results say so
        files = [*session_yamls, *observations]
        inputs = {"inputs": [p for p in files if Path(p).is_file()]}
        prov = provenance.record("mount_fit", inputs, {"mrcal_fit": dict(settings or {})})
        for out in (out_yaml, out_model):
            failure.form(out)(out, carried, prov, None)
        LOG.info("mount: no joint fit, a session failed (%s)", carried.sentence())
        return None
    fs = config.settings(linefit.FitSettings, settings, "mrcal_fit")
    metas = [
        {**session.read_session_meta(y), "path": str(y)} for y in session_yamls
    ]  # `path` names the session.yaml in messages
    mount_id = (metas[0].get("mount") or {}).get("id")
    for meta, y in zip(metas, session_yamls, strict=True):
        if (meta.get("mount") or {}).get("id") != mount_id:
            raise LinecalError(
                y,
                f"its mount.id is not {mount_id!r}, the mount it was fitted with",
                "rerun the workflow (the mounts are read from session.yaml when it starts)",
            )
    if turntables is None:
        turntables = [Path(y).parent / "turntable.vnl" for y in session_yamls]
    obs = [read_observations(p) for p in observations]
    # revision 3 (linecal.head): a pan_over_tilt head's tilt per observation
    widen = fs.unstated_head == "widen"
    obs = [head.with_tilt(o, m, t, widen) for o, m, t in zip(obs, metas, turntables, strict=True)]
    tilted = any(head.reads_turntable(m, widen) for m in metas)
    LOG.info("mount %s: %d sessions, %s", mount_id, len(metas), fs.lensmodel)
    fit = linefit.fit_mount(list(zip(obs, metas, strict=True)), fs, progress=LOG.info)
    block = fit.to_dict()
    for entry, path in zip(block["sessions"], session_paths, strict=True):
        entry["session"] = str(path)
    LOG.info(
        "mount %s: fx %.3f +- %.3f px, u0 %.3f +- %.3f px, c [%.3f, %.3f] mm (%s)",
        mount_id,
        fit.fx_px,
        fit.sigmas["fx"],
        fit.u0_px,
        fit.sigmas["u0"],
        fit.values["c_x"],
        fit.values["c_z"],
        fit.message,
    )
    for entry in block["sessions"]:
        if entry["flagged"]:
            LOG.warning(
                "%s differs from its mount %s: fx by %.1f sigma, u0 by %.1f sigma (moved "
                "between sessions? another lens setting?)",
                entry["session"],
                mount_id,
                entry["fx_minus_mount_sigmas"],
                entry["u0_minus_mount_sigmas"],
            )
    meta0 = {k: v for k, v in metas[0].items() if k != "path"}
    doc = {
        "mount": dict(meta0["mount"]),
        "lens": meta0["lens"],
        "sensor": dict(meta0["sensor"]),
        "sessions": [str(p) for p in session_paths],
        "axis_offset_mm": block["axis_offset_mm"],
        "axis_offset_sigma_mm": block["axis_offset_sigma_mm"],
        "mrcal": block,
    }
    inputs = {"session_yaml": list(session_yamls), "observations": list(observations)}
    if tilted:  # read for the tilts (revision 2: not read), named as session_yaml[i]
        inputs["turntable"] = list(turntables)
    prov = provenance.record("mount_fit", inputs, {"mrcal_fit": dict(settings or {})})
    provenance.write_yaml_with_provenance(
        out_yaml,
        doc,
        prov,
        header=f"linecal joint fit of mount {mount_id}: {', '.join(map(str, session_paths))}",
    )
    write_cameramodel(out_model, _Model(fit, mount_id), meta0, f"mount {mount_id}", prov)
    if out_covariance is not None:
        from linecal.tools import fitcovariance

        fitcovariance.write_fit_covariance(
            out_covariance, fit, fit.lensmodel, out_yaml, fs.systematic_pan_shapes, prov
        )
    return fit


class _Model:
    """What `calibration.write_cameramodel` reads of a result: the joint fit's model."""

    def __init__(self, fit, mount_id: str):
        self.model_lensmodel = fit.lensmodel
        self.model_intrinsics = fit.intrinsics
        self.model_note = f"the joint fit of mount {mount_id} (linecal.linefit.fit_mount)"
