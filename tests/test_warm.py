"""The warm fork server of the local jobs (linecal.workflow.warm), with real processes.

- rule session's job on a small simulated session, through the server, writes the very
  bytes it writes in its own process (every result, provenance included);
- a job runs in a child of the server (its pid not the job's), in the job's folder and
  environment, and exits with the child's status; without a server (no variable, no
  socket) or when the server cannot run it as its own process would (another start-up
  environment), it runs in its own process, at once;
- each child starts from a new process's state (numpy's random state reseeded, its
  error state and the loggers untouched by the server);
- a job killed while its child works leaves no child running and no output, and the
  server runs the next job;
- the server ends when the workflow's process dies, its socket and folder removed;
- the job's timing file counts the child's CPU and peak memory and the job's own;
- a server that cannot start sets no variable: every job runs in its own process.
"""

import json
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from linecal import config as linecal_config
from linecal.workflow import stages, warm

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not hasattr(os, "pidfd_open"), reason="Linux only")


def job_object(rule: str, outputs: dict, params: dict, inputs=None, logs=None):
    """A job's Snakemake object, as Snakemake's `script:` pickles it for the script."""
    from snakemake.iocontainers import (
        InputFiles,
        Log,
        OutputFiles,
        Params,
        ResourceList,
        Snakemake,
        Wildcards,
    )

    return Snakemake(
        InputFiles(fromdict={k: str(v) for k, v in (inputs or {}).items()}),
        OutputFiles(fromdict={k: str(v) for k, v in outputs.items()}),
        Params(fromdict=params),
        Wildcards(),
        1,
        ResourceList(),
        Log(fromdict={k: str(v) for k, v in (logs or {}).items()}),
        {},
        rule,
        None,
        str(ROOT / "scripts"),
    )


def job_file(folder: Path, script: Path, snakemake, before: str = "") -> Path:
    """The file Snakemake's `script:` runs: its preamble (the job's object unpickled,
    `__file__` the script's own path), `before`, then the script."""
    preamble = (
        f"import pickle; snakemake = pickle.loads({pickle.dumps(snakemake)!r}); "
        f"__real_file__ = __file__; __file__ = {str(script)!r}\n{before}\n"
    )
    path = folder / f"job-{time.monotonic_ns()}.py"
    path.write_text(preamble + script.read_text())
    return path


# this process's environment as the module's server started from it (an import since,
# cv2's, may change it), the server's variable set
STARTED_ENV: dict[str, str] = {}


def job_env(**changes) -> dict:
    """A job's environment: the one the server started from, with Snakemake's thread
    variables of a job of one thread (as the server's), then `changes` (None: removed)."""
    env = {**(STARTED_ENV or os.environ), **{name: "1" for name in warm.THREAD_VARIABLES}}
    for key, value in changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return env


# a job's script: where it ran, with what, and the status it exits with
WHERE_SCRIPT = """\
from linecal.workflow import warm

warm.run(snakemake, __file__)
import os
from pathlib import Path

Path(snakemake.output.where).write_text(
    f"{os.getpid()} {os.getcwd()} {os.environ.get('LINECAL_TEST_MARK')}"
)
raise SystemExit(int(snakemake.params.status))
"""


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """One warm server for the module's jobs: (its folder for logs, the server)."""
    base = tmp_path_factory.mktemp("warm")
    srv = warm.start(base / "warm.log", base / "warm.tsv")
    assert srv is not None
    STARTED_ENV.update(os.environ)
    socket_path = Path(os.environ[warm.SOCKET_ENV])
    deadline = time.monotonic() + 120
    while not socket_path.exists():  # warmed up (a loaded machine may take a while)
        assert srv.process.poll() is None, (base / "warm.log").read_text()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    yield base, srv
    STARTED_ENV.clear()
    warm.stop(srv)
    assert srv.process.returncode == 0
    assert not socket_path.exists()


def where_job(tmp_path, status=0):
    out = tmp_path / "where.txt"
    sm = job_object("where", {"where": out}, {"status": status})
    script = tmp_path / "where_script.py"
    script.write_text(WHERE_SCRIPT)
    return job_file(tmp_path, script, sm), out


def test_a_job_runs_in_the_servers_child_in_its_folder_and_environment(server, tmp_path):
    base, _ = server
    path, out = where_job(tmp_path, status=3)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    env = job_env(LINECAL_TEST_MARK="seen")
    proc = subprocess.Popen([sys.executable, str(path)], cwd=cwd, env=env)
    assert proc.wait(60) == 3  # the child's status
    pid, folder, mark = out.read_text().split()
    assert int(pid) != proc.pid  # not in the job's own process
    assert (folder, mark) == (str(cwd), "seen")
    assert f"child {pid} (rule where) ended: 3" in (base / "warm.log").read_text()


@pytest.mark.parametrize(
    "changes",
    [
        {warm.SOCKET_ENV: None},  # no server: the variable unset
        {warm.SOCKET_ENV: "/nonexistent/linecal-warm/socket"},  # its socket not there
        {"NUMBA_OPT": "1"},  # a start-up variable the server did not start with
        {"OPENBLAS_NUM_THREADS": "2"},  # a job of two threads
    ],
)
def test_a_job_the_server_cannot_take_runs_in_its_own_process_at_once(server, tmp_path, changes):
    path, out = where_job(tmp_path)
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, str(path)], cwd=tmp_path, env=job_env(**changes))
    assert proc.wait(60) == 0
    assert time.monotonic() - t0 < warm.WAIT_S  # no wait for a server that cannot take it
    assert int(out.read_text().split()[0]) == proc.pid


STATE_SCRIPT = """\
from linecal.workflow import warm

warm.run(snakemake, __file__)
import json
import logging
from pathlib import Path

import numpy as np

Path(snakemake.output.state).write_text(
    json.dumps(
        {
            "random": np.random.random(),
            "errstate": np.geterr(),
            "root_handlers": len(logging.getLogger().handlers),
            "linecal_handlers": len(logging.getLogger("linecal").handlers),
        }
    )
)
"""


def test_each_child_starts_from_a_new_processs_state(server, tmp_path):
    """numpy's global random state reseeded in each child (a fork would share the
    server's), numpy's error state and the loggers a new process's."""
    script = tmp_path / "state_script.py"
    script.write_text(STATE_SCRIPT)
    states = []
    for n, env in enumerate((job_env(), job_env(), job_env(**{warm.SOCKET_ENV: None}))):
        out = tmp_path / f"state{n}.json"
        path = job_file(tmp_path, script, job_object("state", {"state": out}, {}))
        subprocess.run([sys.executable, str(path)], env=env, check=True, timeout=60)
        states.append(json.loads(out.read_text()))
    warm_a, warm_b, own = states
    assert warm_a["random"] != warm_b["random"]
    for key in ("errstate", "root_handlers", "linecal_handlers"):
        assert warm_a[key] == warm_b[key] == own[key], key


def test_a_job_of_another_linecal_checkout_runs_in_its_own_process(server, tmp_path):
    out = tmp_path / "where.txt"
    script = tmp_path / "where_script.py"
    script.write_text(WHERE_SCRIPT)
    sm = job_object("where", {"where": out}, {"status": 0})
    other = "from linecal.workflow import warm as _w; _w._package_folder = lambda: '/elsewhere'"
    path = job_file(tmp_path, script, sm, before=other)
    proc = subprocess.Popen([sys.executable, str(path)], env=job_env())
    assert proc.wait(60) == 0
    assert int(out.read_text().split()[0]) == proc.pid
    assert "another linecal (/elsewhere)" in (server[0] / "warm.log").read_text()


SLEEP_SCRIPT = """\
from linecal.workflow import warm

warm.run(snakemake, __file__)
import os
import time
from pathlib import Path

Path(snakemake.output.pid).write_text(str(os.getpid()))
time.sleep(60)
Path(snakemake.output.result).write_text("done")
"""


def gone(pid: int) -> bool:
    """Whether process `pid` has ended and been reaped (a zombie still counts)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def wait_for(condition, seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


def test_a_killed_job_leaves_no_child_running_and_no_output(server, tmp_path):
    pid_file, result = tmp_path / "pid", tmp_path / "result"
    sm = job_object("sleeper", {"pid": pid_file, "result": result}, {})
    script = tmp_path / "sleep_script.py"
    script.write_text(SLEEP_SCRIPT)
    proc = subprocess.Popen([sys.executable, str(job_file(tmp_path, script, sm))], env=job_env())
    wait_for(lambda: pid_file.exists() and pid_file.read_text(), 60, "the child never started")
    child = int(pid_file.read_text())
    assert child != proc.pid
    assert not gone(child)
    proc.kill()
    proc.wait()
    wait_for(lambda: gone(child), 10, "the child outlived its job")
    assert not result.exists()
    path, out = where_job(tmp_path)  # the server takes the next job
    nxt = subprocess.Popen([sys.executable, str(path)], env=job_env())
    assert nxt.wait(60) == 0
    assert int(out.read_text().split()[0]) != nxt.pid


PARENT = """\
import sys, time
from linecal.workflow import warm
server = warm.start(sys.argv[1], sys.argv[2])
print(server.process.pid, warm.os.environ[warm.SOCKET_ENV], flush=True)
time.sleep(600)
"""


def test_the_server_ends_when_the_workflows_process_dies(tmp_path):
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, str(tmp_path / "warm.log"), str(tmp_path / "warm.tsv")],
        stdout=subprocess.PIPE,
        text=True,
        env=job_env(),
    )
    pid, socket_path = parent.stdout.readline().split()
    wait_for(lambda: Path(socket_path).exists(), 120, "the server never listened")
    parent.kill()
    parent.wait()
    wait_for(lambda: gone(int(pid)), 10 + warm.POLL_S, "the server outlived its parent")
    assert not Path(socket_path).parent.exists()  # its socket and folder removed
    assert (tmp_path / "warm.tsv").read_text().startswith("s\th:m:s\tmax_rss\tcpu_time\n")


# the job's script: 0.5 s of CPU and 300 MB touched in the child, then rule's runner
BURN_SCRIPT = """\
from linecal.workflow import warm

warm.run(snakemake, __file__)
import time
from pathlib import Path

import numpy as np

from linecal.workflow.stage import run_rule

block = np.ones(300 * 2**20 // 8)
t0 = time.process_time()
while time.process_time() - t0 < 0.5:
    pass
Path(snakemake.output.child_cpu).write_text(str(time.process_time()))
run_rule(snakemake, lambda: 0)
"""
# the job's own work before it asks the server (in the job's process): 0.3 s of CPU
BURN_BEFORE = """\
import time
_t0 = time.process_time()
while time.process_time() - _t0 < 0.3:
    pass
"""


def test_the_timing_file_counts_the_childs_cpu_and_memory_and_the_jobs_own(server, tmp_path):
    timing, child_cpu = tmp_path / "timing.tsv", tmp_path / "child_cpu"
    sm = job_object(
        "burn", {"timing": timing, "child_cpu": child_cpu}, {}, logs={"log": tmp_path / "b.log"}
    )
    script = tmp_path / "burn_script.py"
    script.write_text(BURN_SCRIPT)
    path = job_file(tmp_path, script, sm, before=BURN_BEFORE)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, str(path)], env=job_env(), check=True, timeout=60)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    own_cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert own_cpu >= 0.3  # the job's own process burned its part
    header, row = timing.read_text().splitlines()
    values = dict(zip(header.split("\t"), row.split("\t"), strict=True))
    # the child's CPU up to its mark, and the job's own: each at least, both counted
    assert float(values["cpu_time"]) >= float(child_cpu.read_text()) + own_cpu - 0.01
    assert float(values["max_rss"]) >= 300  # the child's block, not the job's own size


def session_job(data: Path, results: Path, session_path: str, cfg: dict):
    """Rule session's Snakemake object for one session (as rules/session.smk makes it)."""
    inputs = {k: data / session_path / name for k, name in stages.DATA_FILES.items()}
    res = results / "sessions" / session_path
    outputs = {k: res / name for k, name in stages.result_files().items()}
    bench = results / "benchmarks" / "rules"
    for st in stages.STAGES:
        outputs[f"timing_{st.name}"] = bench / st.name / f"{session_path}.tsv"
    outputs["timing"] = bench / "session" / f"{session_path}.tsv"
    logs = {
        "session": results / "logs" / "session" / f"{session_path}.log",
        **{st.name: results / "logs" / st.name / f"{session_path}.log" for st in stages.STAGES},
    }
    params = {
        "settings": stages.job_settings(cfg),
        "session_path": session_path,
        "figures": str(results / "figures" / "sessions" / session_path),
    }
    return job_object("session", outputs, params, inputs=inputs, logs=logs)


def result_bytes(results: Path) -> dict[str, bytes]:
    """Every file of a run but its logs and timings (which hold times)."""
    return {
        str(p.relative_to(results)): p.read_bytes()
        for p in sorted(results.rglob("*"))
        if p.is_file() and p.relative_to(results).parts[0] not in ("logs", "benchmarks")
    }


def test_a_session_job_in_the_server_writes_the_bytes_of_its_own_process(server, tmp_path, written):
    base, _ = server
    assert written[0] == tmp_path / "s01"  # one small simulated 06mm session
    cfg = linecal_config.load_config(ROOT / "config" / "config.yaml")
    results = tmp_path / "results"
    path = job_file(
        tmp_path, ROOT / "scripts" / "session.py", session_job(tmp_path, results, "s01", cfg)
    )
    runs = {}
    for how, env in (("own", job_env(**{warm.SOCKET_ENV: None})), ("warm", job_env())):
        r = subprocess.run(
            [sys.executable, str(path)], env=env, cwd=ROOT, capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr[-3000:]
        runs[how] = result_bytes(results)
        assert (results / "benchmarks/rules/session/s01.tsv").is_file()
        results.rename(tmp_path / f"results-{how}")  # the same paths for both
    assert "calibration.yaml" in " ".join(runs["own"])
    assert runs["warm"].keys() == runs["own"].keys()
    assert [k for k in runs["own"] if runs["own"][k] != runs["warm"][k]] == []
    assert "(rule session) ended: 0" in (base / "warm.log").read_text()


def test_a_server_that_cannot_start_leaves_every_job_to_its_own_process(tmp_path):
    blocked = tmp_path / "a-file"
    blocked.write_text("")  # its log's folder cannot be made below a file
    before = os.environ.get(warm.SOCKET_ENV)
    folders = set(Path(tempfile.gettempdir()).glob(f"{warm.FOLDER_PREFIX}*"))
    assert warm.start(blocked / "logs" / "warm.log", tmp_path / "warm.tsv") is None
    assert os.environ.get(warm.SOCKET_ENV) == before  # no variable for the jobs
    assert set(Path(tempfile.gettempdir()).glob(f"{warm.FOLDER_PREFIX}*")) <= folders
