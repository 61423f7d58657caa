# Helpers of rules/handover.smk (included from it): the hand-over files, the lens
# labels drift groups by, and rule all's share of them (final_outputs).

from linecal.tools import handover as linecal_handover
from linecal.tools import verify as linecal_verify

DRIFT = f"{RESULTS}/drift"
# {lens label: its sessions}: what drift groups by (session.yaml's `lens`; the
# simulator's label for a synthetic session not written yet)
LENS_GROUPS = linecal_verify.lens_groups(
    DATA, SESSIONS, {s: SIM["catalog"][k]["label"] for s, k in SYNTHETIC.items()}
)


# the sessions whose hand-over files rule handover writes; every session, or on a run of
# selected sessions the selected ones (the others' hand-over files stay as they are)
HANDOVER_SESSIONS = SELECTED if PARTIAL else SESSIONS


# a run of selected sessions: the lens labels with a selected session, whose drift it
# draws again (rule drift_of_selected, rules/handover_selected.smk)
SELECTED_LABELS = [lb for lb, ss in LENS_GROUPS.items() if set(ss) & set(SELECTED)]


def selected_of_label(label):
    """The selected sessions of lens label `label` (rule drift_of_selected)."""
    return [s for s in LENS_GROUPS[label] if s in SELECTED]


def handover_files(folder):
    """The hand-over files of the results folder of one calibration."""
    return [str(p) for p in linecal_handover.export_paths(folder).values()]


def handover_batch(sessions):
    """Rule handover's params.entries (handover.write_workflow_exports)."""
    return [
        {
            "calibration": session_result("calibration", s),
            "intrinsics_covariance": session_result("intrinsics_covariance", s),
            "outputs": {
                k: str(p)
                for k, p in linecal_handover.export_paths(
                    f"{RESULTS}/sessions/{s}"
                ).items()
            },
        }
        for s in sessions
    ]


def drift_files(label):
    """results/drift/<label>/: the history and diff figures and drift.json."""
    return {k: f"{DRIFT}/{label}/{n}" for k, n in linecal_verify.DRIFT_FILES.items()}


def drift_batch():
    """Rule drift's params.labels: each lens label's sessions' files, in LENS_GROUPS
    order, and its outputs (scripts/drift.py, verify.write_lens_drift per label)."""
    return [
        {
            "label": label,
            "calibrations": calibration_files(sessions),
            "intrinsics_covariances": [
                session_result("intrinsics_covariance", s) for s in sessions
            ],
            "session_yamls": [
                f"{DATA}/{s}/{linecal_stages.DATA_FILES['session_yaml']}"
                for s in sessions
            ],
            "outputs": drift_files(label),
        }
        for label, sessions in LENS_GROUPS.items()
    ]


def drift_inputs(key):
    """One of rule drift's inputs (`drift_batch`'s key) over every lens label."""
    return [path for entry in drift_batch() for path in entry[key]]


def handover_outputs():
    """Every session's and mount's hand-over files and every lens label's drift (rule
    all on a full run)."""
    files = [f for s in SESSIONS for f in handover_files(f"{RESULTS}/sessions/{s}")]
    files += [f for m in MOUNTS for f in handover_files(f"{RESULTS}/mounts/{m}")]
    return files + [f for label in LENS_GROUPS for f in drift_files(label).values()]


def selected_handover_outputs():
    """A run of selected sessions' share: the selected sessions' and mounts' hand-over
    files and the drift of each lens label with a selected session."""
    files = [f for s in SELECTED for f in handover_files(f"{RESULTS}/sessions/{s}")]
    files += [
        f for m in selected_mounts() for f in handover_files(f"{RESULTS}/mounts/{m}")
    ]
    return files + [f for label in SELECTED_LABELS for f in drift_files(label).values()]
