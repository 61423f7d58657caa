# Helpers of the workflow: config validation, session discovery, targets.
# Rule files hold rules only; every Python function they use lives here.

import os
import re
import sys
import time
from pathlib import Path

from linecal import LinecalError
from linecal import audit as linecal_audit
from linecal import config as linecal_config
from linecal import jobenv as linecal_jobenv
from linecal import safeyaml as linecal_safeyaml
from linecal import session as linecal_session
from linecal import sessionmeta as linecal_sessionmeta
from linecal import simulate as linecal_simulate
from benchmarks import design as linecal_benchdesign
from linecal.workflow import codedigest as linecal_codedigest
from linecal.workflow import folders as linecal_folders
from linecal.workflow import freshness as linecal_freshness
from linecal.workflow import mounts as linecal_mounts
from linecal.workflow import partial as linecal_partial
from linecal.workflow import scheduler as linecal_scheduler
from linecal.workflow import stages as linecal_stages

# every job runs numpy's BLAS on one thread, without numpy's huge-page advice
# (jobs inherit this environment; linecal.config says why)
linecal_config.set_job_environment()
# the package byte-compiled once for every job (linecal.jobenv.compile_package)
linecal_jobenv.compile_package()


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


coerce_booleans(config, ("simulate", "session_figures"))
coerce_booleans(config, ("warm_jobs",))  # linecal.workflow.warm's switch
# Snakemake reads the config files with its own YAML reader, which takes a key given
# twice (the last wins): read each again with linecal's, which refuses it by name
try:
    linecal_config.check_config_files(workflow.configfiles)
except LinecalError as e:
    raise ValueError(str(e)) from None
# snakemake.utils.validate's check and defaults, its schema parsed by libyaml
if not workflow.modifier.skip_validation:
    linecal_config.validate(config)

DATA = str(Path(config["data_dir"]))
RESULTS = str(Path(config["results_dir"]))
SIM = config["simulation"]
SIM_FOLDER = SIM["folder"]
try:  # apart, neither a filesystem root, the simulator's folder a session path
    linecal_folders.check_folders(
        DATA, RESULTS, SIM_FOLDER if config["simulate"] else None
    )
except LinecalError as e:
    raise ValueError(str(e)) from None
ENV = "../env/linecal.yaml"
# each job's wall time, CPU time and peak memory: the rules' output `timing` (written by
# the job, linecal.workflow.stage.job_timing, in the columns of Snakemake's `benchmark:`
# files, which Snakemake's own process would sample); not results: they differ run to
# run, and the audit leaves them out
RULE_BENCHMARKS = f"{RESULTS}/benchmarks/rules"


def timing(name):
    """A rule's output `timing`: its job's time, CPU and peak memory, RULE_BENCHMARKS/
    <name>.tsv (linecal.workflow.stage.run_rule writes it)."""
    return f"{RULE_BENCHMARKS}/{name}.tsv"


def synthetic_sessions():
    """{session path: lens key} of the sessions the simulate rule makes (none with
    simulate=false)."""
    if not config["simulate"]:
        return {}
    unknown = [k for k in SIM["lenses"] if k not in SIM["catalog"]]
    if unknown:
        raise ValueError(
            f"config simulation.lenses names {unknown}, not in simulation.catalog "
            f"(known: {sorted(SIM['catalog'])}); add them to the catalog or drop them"
        )
    return {
        f"{SIM_FOLDER}/{lens}/s{i:02d}": lens
        for lens in SIM["lenses"]
        for i in range(1, SIM["sessions_per_lens"] + 1)
    }


def one_data_root():
    """Refuse a data root other than the one whose results are in RESULTS already (the
    tables' provenance records it): two roots would share results/sessions/ and the
    tables."""
    record = Path(f"{RESULTS}/tables/failed_sessions.csv.provenance.yaml")
    if not record.is_file():
        return
    before = (
        (linecal_safeyaml.load(record, result=True) or {})
        .get("config", {})
        .get("data_dir")
    )
    if before is None or os.path.abspath(before) == os.path.abspath(DATA):
        return
    raise ValueError(
        f"{RESULTS}/ holds the results of data root {before!r}, and this run's data_dir is "
        f"{DATA!r}: its sessions would go beside the others under {RESULTS}/sessions/ and "
        "the tables would describe them alone. To run part of the data root, keep data_dir "
        "and select sessions, e.g. --config 'sessions=lab/*'; to keep another data root's "
        "results apart, give it its own results_dir=..."
    )


SYNTHETIC = synthetic_sessions()
SESSIONS = sorted(set(linecal_session.discover_sessions(DATA)) | set(SYNTHETIC))
# config `sessions`: the sessions this run builds (all by default); the others stay as
# they are, and the tables are rebuilt after them (rule tables_of_selected)
try:
    SELECTED = linecal_config.selected_sessions(SESSIONS, config["sessions"])
except LinecalError as e:
    raise ValueError(str(e)) from None
PARTIAL = SELECTED != SESSIONS
# the selected sessions' session.yaml that pass the schema check now (this process has
# jsonschema loaded), by digest, in the jobs' environment: rule session's job checks
# only other bytes (linecal.sessionmeta)
os.environ[linecal_sessionmeta.SCHEMA_CHECKED_ENV] = (
    linecal_sessionmeta.schema_checked_environment(
        f"{DATA}/{s}/{linecal_stages.DATA_FILES['session_yaml']}" for s in SELECTED
    )
)
one_data_root()


def expire_altered():
    """A result changed after its job wrote it (edited, truncated, its sidecar gone) is
    made older than its inputs, so that Snakemake reruns its job before any job reads
    it (linecal.workflow.freshness: what Snakemake's own freshness cannot see)."""
    if not workflow.is_main_process:
        return {}
    altered = linecal_freshness.altered_results(RESULTS)
    linecal_freshness.expire(altered)
    for path, why in sorted(altered.items())[:10]:
        print(
            f"linecal: {path}: {why}; the job that writes it runs again",
            file=sys.stderr,
        )
    if len(altered) > 10:
        print(f"linecal: ... and {len(altered) - 10} more results", file=sys.stderr)
    return altered


ALTERED = expire_altered()


def rerun_tables_after_failures():
    """A full run while failed_sessions.csv lists a failed session runs rule tables again
    (its output set older than its inputs), so that its end says so and exits non-zero
    (`report_failures`) as the run that found the failure did: what Snakemake cannot
    do, as a failure result is a result to it, and a run with nothing to do has no end
    hook."""
    if not workflow.is_main_process or PARTIAL:
        return
    if linecal_partial.failure_summary(RESULTS, DATA, len(SESSIONS)):
        linecal_freshness.expire([f"{RESULTS}/tables/failed_sessions.csv"])


rerun_tables_after_failures()
# when the DAG was built: the results modified since are this run's jobs' (mark_written)
RUN_STARTED_NS = time.time_ns()


def synthetic_mount_ids():
    """{session path: mount.id or None} of the synthetic sessions (their session.yaml
    may not be written yet)."""
    return {
        s: linecal_simulate.mount_id(SIM, lens, int(Path(s).name.lstrip("s")))
        for s, lens in SYNTHETIC.items()
    }


# {mount id: [session paths]}: the sessions sharing mount.id, grouped at DAG build
MOUNTS = linecal_mounts.mount_groups(DATA, SESSIONS, synthetic_mount_ids())


def alternatives(names):
    """A regex matching exactly `names` (and nothing when there are none)."""
    return "|".join(re.escape(n) for n in names) or "(?!x)x"


BENCH_ACCURACY = config["benchmarks"]["accuracy"]
BENCH_SCENARIOS = [sc.name for sc in linecal_benchdesign.scenarios(BENCH_ACCURACY)]
BENCH_DIR = f"{RESULTS}/benchmarks"


wildcard_constraints:
    session=alternatives(SESSIONS),
    mount=alternatives(MOUNTS),
    lens=alternatives(SIM["lenses"]),
    index=r"\d\d+",  # s01 .. s99, s100 ..


def session_file(name):
    """Input function: a file of the session's data directory."""

    def path(wildcards):
        return f"{DATA}/{wildcards.session}/{name}"

    return path


def flat_files(wildcards):
    """{flat, dark: path} of the session's flat-field captures, those it has: for a
    synthetic session those its catalog entry makes, for other data those present."""
    lens = SYNTHETIC.get(wildcards.session)
    if lens is not None:
        names = linecal_simulate.flat_files(SIM, lens)
    else:
        names = [
            n
            for n in ("flat.png", "dark.png")
            if Path(f"{DATA}/{wildcards.session}/{n}").is_file()
        ]
    return {Path(n).stem: f"{DATA}/{wildcards.session}/{n}" for n in names}


# The per-session stages, declared once (linecal.workflow.stages.STAGES): the stage
# rules (rules/stages.smk, config session_jobs: stages) and rule session's job
# (rules/session.smk, the default) are made from it by the helpers below.
STAGES = linecal_stages.STAGES
JOB_STAGES = tuple(st.name for st in STAGES)
# config session_jobs: "one" job per session (rule session) or one job per "stages"
ONE_JOB = config["session_jobs"] == "one"
SESSION_DATA = f"{DATA}/{{session}}"
SESSION_RESULTS = f"{RESULTS}/sessions/{{session}}"
RESULT_FILES = linecal_stages.result_files()


def session_result(key, session="{session}"):
    """A session's result by its output key in the stage table (e.g. "calibration")."""
    return f"{RESULTS}/sessions/{session}/{RESULT_FILES[key]}"


# The package code each rule's work runs (linecal.workflow.codedigest): its params.code,
# so that Snakemake's params trigger reruns the results whose code changed. Not the
# benchmark rules: they run when asked for (an hour for the accuracy benchmark), and
# their outputs record the commit they were made at.
CODE = linecal_codedigest.CodeDigest(
    [Path(linecal_session.__file__).parent, Path(linecal_benchdesign.__file__).parent],
    cache=".snakemake/linecal/code-digest.json",
)


def code_digest(script, stage=None):
    """The digest of the package code that scripts/<script> runs (of a stage rule: the
    stage's own work, `stage.work`, of the stage table)."""
    work = getattr(stage, "work", None)
    narrow = {work.__module__: getattr(work, "__name__", "")} if work else None
    digest = CODE.script(f"{workflow.basedir}/scripts/{script}", narrow)
    if workflow.is_main_process:
        CODE.save()
    return digest


def stage_rule_files(stage):
    """({input key: path}, {output key: path}) of a stage's rule (wildcard {session})."""
    return linecal_stages.stage_files(stage, SESSION_DATA, SESSION_RESULTS)


def stage_rule_params(stage):
    """A stage rule's params: the config blocks it reads, the session path."""
    params = {
        "settings": linecal_stages.job_settings(config, [stage]),
        "session_path": "{session}",
    }
    params["code"] = code_digest("stage.py", stage)  # the stage's package code
    return params


def session_inputs():
    """Rule session's input files of the data folder (every stage's), without the flat
    field (flat_files)."""
    inputs = {}
    for stage in STAGES:
        for key, path in stage_rule_files(stage)[0].items():
            if key in linecal_stages.DATA_FILES:
                inputs.setdefault(key, path)
    return inputs


def session_outputs():
    """Rule session's outputs: every stage's results, then each stage's timing and the
    job's own."""
    outputs = {}
    for stage in STAGES:
        outputs.update(stage_rule_files(stage)[1])
    for stage in STAGES:
        outputs[f"timing_{stage.name}"] = timing(f"{stage.name}/{{session}}")
    outputs["timing"] = timing("session/{session}")
    return outputs


def session_logs():
    """Rule session's logs: the job's own and each stage's."""
    logs = {"session": f"{RESULTS}/logs/session/{{session}}.log"}
    for stage in STAGES:
        logs[stage.name] = f"{RESULTS}/logs/{stage.name}/{{session}}.log"
    return logs


def session_settings():
    """The config blocks of rule session's stages (those their own rules pass)."""
    return linecal_stages.job_settings(config)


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
    if chosen is not None and chosen not in SESSIONS:
        raise ValueError(
            f"config iteration_tables_session {chosen!r} is not among the sessions found "
            f"below {DATA}; set it to one of {SESSIONS[:5]}... or to null"
        )
    return chosen


def calibration_files(sessions=None):
    return [
        session_result("calibration", s)
        for s in (SESSIONS if sessions is None else sessions)
    ]


def truth_sessions():
    """Sessions with a truth.yaml (synthetic: made here or found in the data)."""
    return [
        s for s in SESSIONS if s in SYNTHETIC or Path(f"{DATA}/{s}/truth.yaml").exists()
    ]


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


def session_results(sessions):
    """Every result of the sessions (each stage's outputs): all asked for, so that
    Snakemake reruns a session whose result was deleted (it checks only the outputs
    some target or job asks for)."""
    return [session_result(key, s) for s in sessions for key in RESULT_FILES]


def final_outputs():
    """Every session's results, the tables and the cross-check; with config `sessions`,
    the selected sessions' results alone (the tables follow after the run)."""
    if not SESSIONS:
        raise ValueError(
            f"no sessions found below {DATA!r} (no session.yaml) and simulate is off; "
            "point --config data_dir=... at your sessions or set simulate=true"
        )
    if PARTIAL:
        return (
            session_results(SELECTED)
            + mount_outputs(selected_mounts(), table=False)
            + selected_handover_outputs()  # rules/handover_helpers.smk
            + [SELECTED_TABLES_DONE]
        )
    return (
        session_results(SESSIONS)
        + table_files()
        + [f"{RESULTS}/tables/crosscheck.{ext}" for ext in ("csv", "md")]
        + mount_outputs()
        + handover_outputs()  # rules/handover.smk
    )


def mount_inputs(name):
    """Input function: a file of every session of the mount (`MOUNTS`): a file of its
    data folder by its key (linecal.workflow.stages.DATA_FILES, e.g. "turntable") or a
    result of the session by its key (e.g. "observations")."""

    def paths(wildcards):
        sessions = MOUNTS[wildcards.mount]
        if name in linecal_stages.DATA_FILES:
            return [f"{DATA}/{s}/{linecal_stages.DATA_FILES[name]}" for s in sessions]
        return [session_result(name, s) for s in sessions]

    return paths


def mount_calibration_files():
    return [f"{RESULTS}/mounts/{m}/calibration.yaml" for m in MOUNTS]


def selected_mounts():
    """The mounts a run of selected sessions (config `sessions`) builds: those whose
    sessions are all selected (a mount needs every one of its sessions)."""
    return [m for m, sessions in MOUNTS.items() if set(sessions) <= set(SELECTED)]


def mount_outputs(mounts=None, table=True):
    """Each mount's results and certificate (of `mounts`, default all), and the mounts
    table (none without mounts)."""
    mounts = list(MOUNTS) if mounts is None else mounts
    if not mounts:
        return []
    files = ("calibration.yaml", "camera.cameramodel", "certificate.html")
    out = [f"{RESULTS}/mounts/{m}/{f}" for m in mounts for f in files]
    return out + (
        [f"{RESULTS}/tables/mounts.{e}" for e in ("csv", "md")] if table else []
    )


def of_selected(paths):
    """The paths of the selected sessions (`/sessions/<path>/` in them); all paths on a
    full run, none across sessions on a partial one."""
    if not PARTIAL:
        return list(paths)
    marks = [f"/sessions/{s}/" for s in SELECTED]
    return [p for p in paths if any(m in str(p) for m in marks)]


def audit_state(wildcards):
    """Digest of the state of results/ and the data (stat only): reruns audit_report on change."""
    outs = [f"{RESULTS}/audit/audit.md", f"{RESULTS}/audit/audit.csv"]
    return linecal_audit.state_digest(RESULTS, DATA, exclude=outs)


def stage_settings():
    """Each stage's config block as its rule passes it; results made with others are stale."""
    return {
        **linecal_stages.stage_settings(config),
        "mount_fit": {"mrcal_fit": dict(config["mrcal_fit"])},
    }


RESULTS_LOCK = []


def hold_results_lock():
    """onstart: the results folder's lock (linecal.workflow.folders.lock_results), held
    by this process until it ends; another run on it stops here with a message."""
    try:
        RESULTS_LOCK.append(linecal_folders.lock_results(RESULTS))
    except LinecalError as e:
        raise ValueError(str(e)) from None


def local_rate_limit():
    """onstart: a local run's scheduler without Snakemake's default rate limit, which
    would start a scheduling round every second (linecal.workflow.scheduler)."""
    linecal_scheduler.drop_default_rate_limit(workflow)


# The warm fork server of a local run's jobs (config warm_jobs; linecal.workflow.warm):
# the jobs of these rules (their scripts call warm.run; the session figures' rules are
# one per lens folder) fork from it, their libraries imported and numba's kernels loaded
# once per run; the figure rules' jobs have matplotlib's imported there too
WARM_RULES = ("session", "tables", "crosscheck", "handover")
WARM_FIGURE_RULES = ("aggregate_figures", "drift")
WARM_FIGURE_PREFIX = "session_figures_"
WARM_SERVER = []


def start_warm_server():
    """onstart: on a local run with config warm_jobs that has jobs of those rules, the
    warm server (its log logs/warm.log, its own CPU RULE_BENCHMARKS/warm.tsv)."""
    from linecal.workflow import warm as linecal_warm

    linecal_warm.forget()  # an outer run's, inherited
    if not config.get("warm_jobs", True) or not workflow.local_exec:
        return
    rules = {job.rule.name for job in workflow.dag.needrun_jobs()}
    figures = any(
        r in WARM_FIGURE_RULES or r.startswith(WARM_FIGURE_PREFIX) for r in rules
    )
    if figures or rules & set(WARM_RULES):
        server = linecal_warm.start(f"{RESULTS}/logs/warm.log", timing("warm"), figures)
        WARM_SERVER.append(server)


def stop_warm_server():
    """onsuccess / onerror: the warm server ended, its socket removed."""
    from linecal.workflow import warm as linecal_warm

    while WARM_SERVER:
        linecal_warm.stop(WARM_SERVER.pop())


def after_run(when):
    """onerror / onsuccess: this run's results entered as intact
    (linecal.workflow.freshness.mark_written); then, after a run of the default target,
    on error the results across sessions that are no longer current removed
    (`drop_not_current`), on success the failed sessions said (`report_failures`).
    Snakemake's scheduling is over: a pending re-evaluation timer (a run that keeps its
    rate limit), which the process would wait for before it exits, is cancelled
    (linecal.workflow.scheduler)."""
    linecal_scheduler.end_rescheduling_timers()
    linecal_freshness.mark_written(RESULTS, RUN_STARTED_NS)
    targets = set(workflow.dag_settings.targets or ())
    if targets and "all" not in targets:
        return
    if when == "success":
        report_failures()
    else:
        drop_not_current()


def partial_run_fields():
    """The fields of linecal.workflow.partial.PartialRun of this run: what the tables
    across sessions are written from after a run of selected sessions."""
    return {
        "results_dir": RESULTS,
        "data_dir": DATA,
        "sessions": list(SESSIONS),
        "truths": {s: f"{DATA}/{s}/truth.yaml" for s in truth_sessions()},
        "iteration_session": iteration_tables_session(),
        "builtin": SIM_FOLDER,
        "settings": stage_settings(),
        "not_selected": [s for s in SESSIONS if s not in SELECTED],
        "figures": {name: f"{FIGURES}/{name}.png" for name in AGGREGATE_FIGURES},
    }


# a run of selected sessions: its tables job's record (rule tables_of_selected), in
# logs/ with the other records the audit and the freshness check leave out
SELECTED_TABLES_DONE = f"{RESULTS}/logs/tables_of_selected.done"


def not_selected_state(wildcards):
    """Param function: the state (stat) of the sessions a run of selected sessions does
    not build: rule tables_of_selected runs again when one of them changed."""
    return linecal_partial.sessions_state(
        RESULTS, DATA, [s for s in SESSIONS if s not in SELECTED]
    )


def report_failures():
    """onsuccess: after a run with a failed session (failed_sessions.csv), its summary
    line and a non-zero exit: the run did not calibrate everything. Each failure's
    line (session, stage, file, problem, fix) is printed by linecal's console."""
    summary = linecal_partial.failure_summary(RESULTS, DATA, len(SESSIONS))
    if summary is None:
        return
    print(summary[-1], file=sys.stderr)  # each failure's line: linecal's console, once
    # SystemExit, not an exception Snakemake would print with its traceback: its locks
    # and console are closed on the way out
    raise SystemExit(1)


def drop_not_current():
    """onerror: remove the tables and figures across sessions that are no longer current
    (made from a result the run removed or replaced): what Snakemake cannot do, as it
    removes only the outputs of a job that failed, not those of jobs that did not run
    (linecal.workflow.partial.drop_not_current). A job fails on a bug or a full disk; a
    session's bad input is its failure results, not an error of the run."""
    across = table_files() + [f"{RESULTS}/tables/crosscheck.{e}" for e in ("csv", "md")]
    across += [f"{FIGURES}/{name}.png" for name in AGGREGATE_FIGURES]
    for line in linecal_partial.drop_not_current(RESULTS, across, stage_settings()):
        print(line, file=sys.stderr)
