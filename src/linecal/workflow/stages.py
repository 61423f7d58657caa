"""Each per-session stage declared once: its files, the config blocks it reads, its work.

    for st in STAGES: st.name, st.inputs, st.outputs, st.settings, st.work
    files = stage_files(STAGES[0], "data", "results", "synthetic/06mm/s01")

A stage reads files of the session's data folder (`DATA_FILES`' keys; the flat
field's `flat` / `dark` when it has them) and results of the stages before it
(their output keys), and writes its `outputs` to results/sessions/<session>/.
Everything that names a stage's files is made from `STAGES`: the stage rules of
config `session_jobs: stages` and the job of rule `session` (rules/common.smk's
`stage_rule_*` / `session_*` helpers), the chain runner (`chain.stage_work`,
`chain.run_session`), the failure results a failed stage writes in place of
its outputs (linecal.workflow.failure: one form per kind of file, by its
suffix), the config a result is checked against (`stage_settings`). A new
stage or a new output is one entry here (and its work function).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from linecal.calibration import SESSION_FILES

# the files of a session's data folder a stage may read (docs/session-format.md)
DATA_FILES = SESSION_FILES
FLAT_FILES = ("flat", "dark")  # flat.png, dark.png: read when the session has them


@dataclass(frozen=True)
class Stage:
    """One per-session stage: `work(files, settings, session_path)` with `files` every
    input and output key -> its path, `settings` the config blocks named in
    `settings`."""

    name: str
    inputs: tuple[str, ...]  # DATA_FILES keys and earlier stages' output keys
    outputs: Mapping[str, str]  # output key -> file name in results/sessions/<session>/
    settings: tuple[str, ...]  # the config blocks it reads
    work: Callable[[Mapping, Mapping, str], object]
    flat_field: bool = False  # reads flat.png / dark.png when the session has them
    resources: Mapping[str, int] = field(default_factory=dict)  # its own job's (stages)
    local: bool = False  # its own job runs on the submit host (session_jobs: stages)


def _extract_edges(f: Mapping, s: Mapping, session_path: str):
    from linecal.workflow import steps

    return steps.extract_edges(
        f["session_yaml"],
        f["captures"],
        f["turntable"],
        f["edges"],
        f["observations"],
        dict(s["edges"]),
        flat_png=f.get("flat"),
        dark_png=f.get("dark"),
        data_root=data_root(f["session_yaml"], session_path),
    )


def data_root(session_yaml, session_path: str) -> Path:
    """The folder a session's files must resolve inside: its data root (session.yaml's
    folder less the session path: data/<session_path>/session.yaml -> data), or, for
    files not laid out so (a benchmark's scratch folder), session.yaml's own folder."""
    folder = Path(session_yaml).parent
    parts = Path(session_path).parts
    if not parts or folder.parts[len(folder.parts) - len(parts) :] != parts:
        return folder
    return folder.parents[len(parts) - 1]


def _solve_paper(f: Mapping, s: Mapping, session_path: str):
    from linecal.workflow import steps

    return steps.solve_paper(
        f["session_yaml"],
        f["edges"],
        f["paper"],
        dict(s["paper_solver"]),
        s["paper_edges"],
        f["observations"],
    )


def _fit_mrcal(f: Mapping, s: Mapping, session_path: str):
    from linecal.workflow import steps

    return steps.fit_mrcal(
        f["session_yaml"],
        f["observations"],
        f["mrcal"],
        f["residuals"],
        dict(s["mrcal_fit"]),
        turntable_vnl=f["turntable"],
        out_covariance=f["intrinsics_covariance"],
    )


def _calibration(f: Mapping, s: Mapping, session_path: str):
    from linecal.calibration import write_calibration

    return write_calibration(
        {key: f[key] for key in SESSION_FILES},
        f["paper"],
        session_path,
        f["calibration"],
        f["mrcal"],
        f["model"],
    )


def _certificate(f: Mapping, s: Mapping, session_path: str):
    from linecal.certificate import write_certificate

    return write_certificate(f["calibration"], f["certificate"])


# in the order a session runs them; the graph: extract_edges -> {solve_paper, fit_mrcal}
# (independent: the fit starts from the nominal focal length) -> calibration (which
# fails the session only when neither method gave a result) -> certificate
STAGES: tuple[Stage, ...] = (
    Stage(
        "extract_edges",
        ("session_yaml", "captures", "turntable"),
        {"edges": "edges.vnl", "observations": "observations.vnl.gz"},
        ("edges",),
        _extract_edges,
        flat_field=True,
        resources={"mem_mb": 2000, "runtime": 15},
    ),
    Stage(
        "solve_paper",
        ("session_yaml", "edges", "observations"),
        {"paper": "paper.yaml"},
        ("paper_solver", "paper_edges"),
        _solve_paper,
        resources={"mem_mb": 1000, "runtime": 10},
    ),
    Stage(
        "fit_mrcal",
        # turntable.vnl: a pan_over_tilt head's tilts (linecal.head.with_tilt)
        ("session_yaml", "observations", "turntable"),
        {
            "mrcal": "mrcal.yaml",
            "residuals": "residuals.vnl.gz",
            # the intrinsics' covariance, for the hand-over (linecal.tools.fitcovariance)
            "intrinsics_covariance": "intrinsics_covariance.json",
        },
        ("mrcal_fit",),
        _fit_mrcal,
        resources={"mem_mb": 3000, "runtime": 15},
    ),
    Stage(
        "calibration",
        ("session_yaml", "captures", "turntable", "paper", "mrcal"),
        {"calibration": "calibration.yaml", "model": "camera.cameramodel"},
        (),
        _calibration,
        local=True,
    ),
    Stage(
        "certificate",
        ("calibration",),
        {"certificate": "certificate.html"},
        (),
        _certificate,
        local=True,
    ),
)
# the session figures read these results (rule session_figures)
FIGURE_INPUTS = ("calibration", "edges", "observations", "residuals")


def by_name(stages=STAGES) -> dict[str, Stage]:
    return {st.name: st for st in stages}


def result_files(stages=STAGES) -> dict[str, str]:
    """{output key: file name} of every stage's outputs, in stage order."""
    return {key: name for st in stages for key, name in st.outputs.items()}


def producer(stages=STAGES) -> dict[str, str]:
    """{output key: the stage that writes it}."""
    return {key: st.name for st in stages for key in st.outputs}


def stage_settings(config: Mapping, stages=STAGES) -> dict[str, dict]:
    """{stage: {block: config[block]}} of the stages that read config."""
    return {st.name: {b: _plain(config[b]) for b in st.settings} for st in stages if st.settings}


def job_settings(config: Mapping, stages=STAGES) -> dict:
    """Every config block the stages read, once (rule session's params.settings)."""
    return {b: _plain(config[b]) for st in stages for b in st.settings}


def _plain(value):
    return dict(value) if isinstance(value, Mapping) else value


def stage_files(
    stage: Stage,
    data_folder,
    results_folder,
    flat: Mapping[str, str] | None = None,
    stages=STAGES,
) -> tuple[dict[str, str], dict[str, str]]:
    """({input key: path}, {output key: path}) of `stage` for one session: its data
    folder, its results folder (results/sessions/<session>) and the flat field's
    {flat, dark: path} that it has."""
    data, results = str(data_folder), str(results_folder)
    files = result_files(stages)
    inputs = {
        key: f"{data}/{DATA_FILES[key]}" if key in DATA_FILES else f"{results}/{files[key]}"
        for key in stage.inputs
    }
    if stage.flat_field:
        inputs.update({k: v for k, v in (flat or {}).items() if k in FLAT_FILES})
    outputs = {key: f"{results}/{name}" for key, name in stage.outputs.items()}
    return inputs, outputs
