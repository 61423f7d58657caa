# Helpers of the workflow: config validation, session discovery, targets.
# Rule files hold rules only; every Python function they use lives here.

import os
import re
from pathlib import Path

from snakemake.utils import validate

from linecal import LinecalError
from linecal import audit as linecal_audit
from linecal import config as linecal_config
from linecal import session as linecal_session
from linecal import tables as linecal_tables
from linecal.studies import design as linecal_benchdesign
from linecal.workflow import stage as linecal_stage

# every job runs numpy's BLAS on one thread (jobs inherit this environment)
os.environ.update(linecal_config.BLAS_ONE_THREAD)


def coerce_booleans(cfg, keys=("simulate",)):
    """`--config simulate=false` arrives as the string 'false': make it a boolean."""
    words = {
        "true": True,
        "yes": True,
        "1": True,
        "false": False,
        "no": False,
        "0": False,
    }
    for key in keys:
        value = cfg.get(key)
        if isinstance(value, str) and value.strip().lower() in words:
            cfg[key] = words[value.strip().lower()]


coerce_booleans(config)
validate(config, str(linecal_config.schema_path("config")))

DATA = str(Path(config["data_dir"]))
RESULTS = str(Path(config["results_dir"]))
SIM = config["simulation"]
SIM_FOLDER = SIM["folder"]
ENV = "../env/linecal.yaml"
# each job's wall time, CPU time and peak memory (the rules' `benchmark:` files);
# not results: they differ run to run, and the audit leaves them out
RULE_BENCHMARKS = f"{RESULTS}/benchmarks/rules"


def synthetic_sessions():
    """Session paths the simulate rule makes (empty with simulate=false)."""
    if not config["simulate"]:
        return []
    unknown = [k for k in SIM["lenses"] if k not in SIM["catalog"]]
    if unknown:
        raise ValueError(
            f"config simulation.lenses names {unknown}, not in simulation.catalog "
            f"(known: {sorted(SIM['catalog'])}); add them to the catalog or drop them"
        )
    return [
        f"{SIM_FOLDER}/{lens}/s{i:02d}"
        for lens in SIM["lenses"]
        for i in range(1, SIM["sessions_per_lens"] + 1)
    ]


SYNTHETIC = synthetic_sessions()
SESSIONS = sorted(set(linecal_session.discover_sessions(DATA)) | set(SYNTHETIC))


def alternatives(names):
    """A regex matching exactly `names` (and nothing when there are none)."""
    return "|".join(re.escape(n) for n in names) or "(?!x)x"


BENCH_ACCURACY = config["benchmarks"]["accuracy"]
BENCH_SCENARIOS = [sc.name for sc in linecal_benchdesign.scenarios(BENCH_ACCURACY)]
BENCH_DIR = f"{RESULTS}/benchmarks"


wildcard_constraints:
    session=alternatives(SESSIONS),
    lens=alternatives(SIM["lenses"]),
    index=r"\d\d",


def session_file(name):
    """Input function: a file of the session's data directory."""

    def path(wildcards):
        return f"{DATA}/{wildcards.session}/{name}"

    return path


def simulation_params(wildcards):
    """The simulation block reduced to what one synthetic session depends on."""
    keep = {
        k: v
        for k, v in SIM.items()
        if k not in ("lenses", "sessions_per_lens", "catalog")
    }
    return {**keep, "catalog": {wildcards.lens: SIM["catalog"][wildcards.lens]}}


def iteration_tables_session():
    chosen = config["iteration_tables_session"]
    if chosen is None:
        return SESSIONS[0] if SESSIONS else None
    if chosen not in SESSIONS:
        raise ValueError(
            f"config iteration_tables_session {chosen!r} is not among the sessions found "
            f"below {DATA}; set it to one of {SESSIONS[:5]}... or to null"
        )
    return chosen


def calibration_files():
    return [f"{RESULTS}/sessions/{s}/calibration.yaml" for s in SESSIONS]


def truth_sessions():
    """Sessions with a truth.yaml (synthetic: made here or found in the data)."""
    made = set(SYNTHETIC)
    return [s for s in SESSIONS if s in made or Path(f"{DATA}/{s}/truth.yaml").exists()]


def truth_files():
    return [f"{DATA}/{s}/truth.yaml" for s in truth_sessions()]


TABLES = ["table1", "table2", "table3", "table4", "table5"]


def table_files_names():
    names = (
        TABLES + ["failed_sessions"] + (["accuracy_vs_truth"] if truth_files() else [])
    )
    return [f"{n}.{ext}" for n in names for ext in ("csv", "md")]


def table_files():
    return [f"{RESULTS}/tables/{name}" for name in table_files_names()]


def final_outputs():
    if not SESSIONS:
        raise ValueError(
            f"no sessions found below {DATA!r} (no session.yaml) and simulate is off; "
            "point --config data_dir=... at your sessions or set simulate=true"
        )
    return calibration_files() + table_files() + [f"{RESULTS}/tables/crosscheck.csv"]


def audit_state(wildcards):
    """Digest of the state of results/ and the data (stat only): reruns audit_report on change."""
    outs = [f"{RESULTS}/audit/audit.md", f"{RESULTS}/audit/audit.csv"]
    return linecal_audit.state_digest(RESULTS, DATA, exclude=outs)


def tables_after_failure():
    """onerror: build the tables from the sessions that succeeded, list those that did not.

    With `--keep-going` a bad session fails alone; the `tables` rule cannot run
    (one of its inputs is missing), so this builds the same tables from the
    calibration.yaml files that exist and writes failed_sessions.{csv,md} with
    each failure's file, problem and fix (sessions not attempted are listed as
    not run). Snakemake keeps no metadata for these tables; the next complete
    run rebuilds them through the rule.
    """
    targets = set(workflow.dag_settings.targets or ())
    if targets and "all" not in targets:
        return  # e.g. `snakemake benchmark_accuracy`: the tables were not asked for
    done = [
        s for s in SESSIONS if Path(f"{RESULTS}/sessions/{s}/calibration.yaml").exists()
    ]
    failures = linecal_stage.read_failures(f"{RESULTS}/failed", SESSIONS, done)
    chosen = iteration_tables_session()
    try:
        if done:
            linecal_tables.write_workflow_tables(
                f"{RESULTS}/tables",
                [f"{RESULTS}/sessions/{s}/calibration.yaml" for s in done],
                chosen if chosen in done else None,
                {s: f"{DATA}/{s}/truth.yaml" for s in truth_sessions() if s in done},
                failures,
            )
    except LinecalError as e:
        print(f"linecal: tables from the {len(done)} sessions that succeeded: {e}")
        return
    print(
        f"linecal: {len(failures)} of {len(SESSIONS)} sessions did not finish; tables built "
        f"from the {len(done)} that did; see {RESULTS}/tables/failed_sessions.csv"
    )
