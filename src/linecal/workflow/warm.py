"""A warm fork server ("zygote") for the workflow's local jobs (config warm_jobs).

    # rules/common.smk, onstart of a local run; onsuccess / onerror
    server = warm.start(log_path, timing_path)   # exports SOCKET_ENV to the jobs
    warm.stop(server)
    # scripts/session.py (and the figure scripts), before anything heavy
    warm.run(snakemake, __file__)

Every job of the workflow is a new Python process that imports numpy, scipy, numba (and
loads its cached kernels), mrcal, cv2 and jsonschema before it works, the same start-up
each time (docs/benchmarks/speed.md). The server pays it once per run: it imports what
rule session's job imports (WARM_IMPORTS), loads the cached machine code of linecal's
compiled kernels (`load_kernels`), then listens on a Unix socket. A job's script calls
`run` first: it sends the server its standard streams (SCM_RIGHTS), working folder,
environment, script and Snakemake object; the server forks a child that runs the
script there, with those, as the job's own process would, reaps it (os.wait4: its exit
status and rusage) and answers with both; the job exits with that status and writes
its timing file with the child's CPU and peak memory added to its own
(`linecal.workflow.stage.job_timing`). The server's own CPU (its warm-up, its forks) is
its timing file, once per run.

Without a server (the variable unset, its socket not there within WAIT_S, the server
gone or refusing: another interpreter, another start-up environment, START_PREFIXES)
`run` returns and the job runs in its own process, as before: the same files either
way. A child never outlives its job: the server SIGKILLs a child whose job's connection
closed (the job killed) and a child dies with the server (PR_SET_PDEATHSIG); the server
ends when the workflow's process does (`stop`, or os.getppid() polled every POLL_S).
Each child is a fresh fork of the same warm state (garbage frozen, numpy's global
random state reseeded as a new process's is), and nothing a child does reaches the
server or the next child. Linux only (os.pidfd_open); elsewhere no server starts.

`python -m linecal.workflow.warm SOCKET TIMING` runs the server (`serve`).
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

SOCKET_ENV = "LINECAL_WARM_SOCKET"  # the server's socket, in the jobs' environment
WAIT_S = 10.0  # how long a job waits for the server's socket to appear (its warm-up)
POLL_S = 1.0  # how often the server looks whether the workflow's process still runs
REQUEST_TIMEOUT_S = 10.0  # a job's request read by the server within this
STOP_TIMEOUT_S = 10.0  # `stop` waits this long for the server to end, then kills it
PID_FILE = "server.pid"  # beside the socket: the server's pid, for the jobs to look at
FOLDER_PREFIX = "linecal-warm-"  # the socket's folder, in the system's temporary folder

# what rule session's job imports before it works (its stages' modules and libraries;
# lazily imported ones included), the modules of the other rules whose scripts call
# `run` (rules/common.smk's WARM_RULES) and Snakemake's script preamble (unpickling the
# job's object), imported once by the server
WARM_IMPORTS = (
    "numpy",
    "scipy.linalg",
    "scipy.optimize",
    "scipy.sparse",
    "cv2",
    "mrcal",
    "numpysane",
    "jsonschema",
    "yaml",
    "isal.isal_zlib",
    "snakemake.iocontainers",
    "snakemake.logging",
    "linecal.workflow.chain",
    "linecal.workflow.steps",
    "linecal.edges",
    "linecal._edge_kernels",
    "linecal._vnlog_kernels",
    "linecal.linefit.fit",
    "linecal.linefit._kernels",
    "linecal.paper",
    "linecal.calibration",
    "linecal.certificate",
    "linecal.recommend",
    "linecal.tools.fitcovariance",
    "linecal.tables",
    "linecal.crosscheck",
    "linecal.tools.handover",
    "linecal.tools.verify",
)
# and the figure jobs' (warm_up(figures=True)): matplotlib's figure and Agg canvas
FIGURE_IMPORTS = (
    "matplotlib.figure",
    "matplotlib.backends.backend_agg",
    "linecal.plots.figure_files",
)

# the variables Snakemake sets in each job's environment (snakemake.shell: the job's
# threads, 1 for every rule here), set so in the server's too
THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "GOTO_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)
# environment variables read when a process starts or imports its libraries (the
# interpreter's, the loader's, the allocator's, BLAS's, numpy's, numba's, matplotlib's):
# a job whose values differ from the server's is refused (it runs in its own process)
START_PREFIXES = (
    "PYTHON",
    "LD_",
    "GLIBC_",
    "MALLOC_",
    "OMP_",
    "GOTO_",
    "OPENBLAS_",
    "MKL_",
    "VECLIB_",
    "NUMEXPR_",
    "NUMPY_",
    "NUMBA_",
    "MPL",
    "OPENCV_",
)

_IN_CHILD = False  # set in the server's child: `run` then returns at once
# the server's environment as it started, and what its imports changed in it (cv2's
# prepends its library folder to LD_LIBRARY_PATH): a child gets its job's environment
# with those changes, as the job's process would after the same imports
_STARTED_ENV: dict[str, str] = {}
_WARM_ENV_CHANGES: dict[str, str | None] = {}
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def start_environment(environ) -> dict[str, str]:
    """The variables of START_PREFIXES in `environ`."""
    return {k: v for k, v in environ.items() if k.startswith(START_PREFIXES)}


# ------------------------------------------------------------------- the job's side


def run(snakemake, script) -> None:
    """A job's script, first: run `script` (the script's own path, `__file__`) with
    `snakemake` in a child of the warm server and exit with its status, its timing file
    (the rule's output TIMING_OUTPUT) counting the child's CPU and peak memory. Returns
    where there is no server to take it (or in the server's child): the script then
    goes on in this process."""
    if _IN_CHILD:
        return
    path = os.environ.get(SOCKET_ENV)
    conn = _connect(path) if path else None
    if conn is None:
        return
    with conn:
        answer = _ask(conn, snakemake, script)
    if answer is None:
        return  # refused or gone before its child started: run here
    status, usage = answer
    if status == 0:
        from linecal.workflow import stage

        stage.write_job_timing(snakemake, others=[usage])
    sys.exit(status)


def _connect(path: str) -> socket.socket | None:
    """A connection to the server at `path` once it listens (within WAIT_S, while its
    folder and process are there), else None."""
    folder = os.path.dirname(path)
    deadline = time.monotonic() + WAIT_S
    while True:
        try:
            conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            conn.connect(path)
            return conn
        except OSError:
            conn.close()
        if time.monotonic() > deadline or not _server_alive(folder):
            return None
        time.sleep(0.02)


def _server_alive(folder: str) -> bool:
    """Whether the server of `folder` runs (its pid file there, its process not ended:
    an ended one stays a zombie until the workflow's process reaps it)."""
    try:
        pid = int(Path(folder, PID_FILE).read_text())
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except (OSError, ValueError, IndexError):
        return False


def _ask(conn: socket.socket, snakemake, script) -> tuple[int, dict] | None:
    """Send the job; (exit status, the child's rusage) once it ended, or None when the
    server refused it or ended before its child started."""
    header = {
        "executable": os.path.realpath(sys.executable),
        "version": sys.version,
        "env": dict(os.environ),
        "cwd": os.getcwd(),
        "path": list(sys.path),
        "argv": list(sys.argv),
        "script": os.path.abspath(script),
        "package": _package_folder(),
        "rule": str(getattr(snakemake, "rule", "")),
        "job": "/".join(map(str, dict(getattr(snakemake, "wildcards", {}).items()).values())),
    }
    payload = json.dumps(header).encode()
    try:
        body = pickle.dumps(snakemake, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, AttributeError):
        return None  # a job object the child could not get: run here
    sizes = len(payload).to_bytes(8, "little") + len(body).to_bytes(8, "little")
    try:
        socket.send_fds(conn, [sizes], [0, 1, 2])
        conn.sendall(payload + body)
        reader = conn.makefile("rb")
        started = reader.readline()
    except OSError:
        return None
    if not started.startswith(b"S "):
        return None  # refused (the reason in the server's log) or gone
    try:
        done = reader.readline()
    except OSError:
        done = b""
    if not done.startswith(b"D "):
        return _lost(snakemake)
    answer = json.loads(done[2:])
    return int(answer["status"]), answer["usage"]


def _lost(snakemake) -> tuple[int, dict]:
    """The server ended while the job's child ran (the child with it): the job fails."""
    from linecal.errors import LinecalError

    e = LinecalError(
        os.environ.get(SOCKET_ENV),
        "the warm server ended while this job ran in it (its log: logs/warm.log)",
        "run the workflow again (config warm_jobs: false runs every job in its own process)",
    )
    print(f"{getattr(snakemake, 'rule', 'job')}: error: {e}", file=sys.stderr)
    return 1, {}


# ------------------------------------------------------------- the workflow's side


@dataclass(frozen=True)
class Server:
    """A started server: its process, its socket's folder (removed by `stop`)."""

    process: subprocess.Popen
    folder: str


def forget() -> None:
    """SOCKET_ENV out of this process's environment: a run that starts no server of its
    own must not hand its jobs the server of an outer run (a job of which started it)."""
    os.environ.pop(SOCKET_ENV, None)


def start(log_path, timing_path, figures: bool = False) -> Server | None:
    """Start the server (`python -m linecal.workflow.warm`) from the workflow's process,
    its output to `log_path`, its timing file `timing_path`; SOCKET_ENV set in this
    process's environment, which the jobs inherit. None (no variable set) where the
    platform has no pidfd or the server could not be started. figures: import the figure
    jobs' libraries too."""
    if not hasattr(os, "pidfd_open") or not hasattr(socket, "send_fds"):
        return None
    _remove_ended_folders()
    env = dict(os.environ)
    env.update({name: "1" for name in THREAD_VARIABLES})  # as in a job of one thread
    folder = None
    try:
        folder = tempfile.mkdtemp(prefix=FOLDER_PREFIX)
        path = os.path.join(folder, "socket")
        # -P: no working folder on the module path (a job's script has its own there)
        cmd = [sys.executable, "-P", "-m", __name__, path, str(timing_path)]
        Path(log_path).parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "w") as log:
            process = subprocess.Popen(
                [*cmd, *(["--figures"] if figures else [])],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
            )
        Path(folder, PID_FILE).write_text(str(process.pid))
    except OSError:  # no temporary folder, no log: every job runs in its own process
        if folder is not None:
            _remove_folder(folder)
        return None
    os.environ[SOCKET_ENV] = path
    return Server(process, folder)


def _remove_folder(folder: str) -> None:
    """A server's socket folder and its files (only those a server makes there)."""
    for name in ("socket", "socket.new", PID_FILE):
        with contextlib.suppress(OSError):
            os.unlink(os.path.join(folder, name))
    with contextlib.suppress(OSError):
        os.rmdir(folder)


def _remove_ended_folders() -> None:
    """The socket folders of this user's servers that ended without removing theirs
    (killed: SIGKILL leaves it)."""
    for folder in Path(tempfile.gettempdir()).glob(f"{FOLDER_PREFIX}*"):
        with contextlib.suppress(OSError):
            if folder.stat().st_uid == os.getuid() and not _server_alive(str(folder)):
                if (folder / PID_FILE).exists() or time.time() - folder.stat().st_mtime > 60:
                    _remove_folder(str(folder))


def stop(server: Server | None) -> None:
    """End the server (SIGTERM; SIGKILL after STOP_TIMEOUT_S) and remove its socket."""
    if server is None:
        return
    os.environ.pop(SOCKET_ENV, None)
    with contextlib.suppress(ProcessLookupError):
        server.process.terminate()
    try:
        server.process.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        server.process.kill()
        server.process.wait()
    _remove_folder(server.folder)


# -------------------------------------------------------------------- the server


def warm_up(figures: bool = False, parent: int | None = None) -> tuple[int, int]:
    """Import WARM_IMPORTS (and FIGURE_IMPORTS) and load the kernels' cached code, as a
    job's process would before its work, computing nothing; (modules, kernels). Stops
    (_Stop) between imports once process `parent` is no longer this one's parent."""
    import importlib

    from linecal import jobenv

    jobenv.defer_numpy_tools()  # as run_rule does before scipy's import
    for name in (*WARM_IMPORTS, *(FIGURE_IMPORTS if figures else ())):
        if parent is not None and os.getppid() != parent:
            raise _Stop
        importlib.import_module(name)
    return len(sys.modules), load_kernels()


def load_kernels() -> int:
    """Load, from numba's cache, every cached signature of the public kernels (those
    called from Python; the private ones are compiled into them) of linecal's imported
    modules, compiling none: a signature whose cache entry is not this code's is left to
    the job. The number loaded."""
    from numba.core.registry import CPUDispatcher

    loaded = 0
    for name, module in sorted(sys.modules.items()):
        if not name.startswith("linecal.") or module is None:
            continue
        for attr, kernel in sorted(vars(module).items()):
            if attr.startswith("_") or not isinstance(kernel, CPUDispatcher):
                continue
            if getattr(kernel, "__module__", None) != name:
                continue
            loaded += _load_cached(kernel)
    return loaded


def _load_cached(kernel) -> int:
    cache = getattr(kernel, "_cache", None)
    try:
        index = cache._cache_file._load_index()
        codegen = kernel.targetctx.codegen()
    except (AttributeError, OSError, EOFError, pickle.UnpicklingError):
        return 0
    loaded = 0
    for key in index:
        sig = key[0]
        if cache._index_key(sig, codegen) != key:
            continue  # another machine's or an older code's entry
        kernel.compile(sig)  # a cache hit: loads it
        loaded += 1
    return loaded


class _Stop(Exception):
    pass


def _raise_stop(signum, frame):
    raise _Stop


@dataclass(frozen=True)
class _Job:
    pid: int
    pidfd: int
    conn: socket.socket
    rule: str  # and its wildcards, for the log


def serve(path: str, timing_path, figures: bool = False) -> int:
    """The server: warm up, listen on `path`, fork a child per job, until SIGTERM or
    the workflow's process ends; its socket then removed and its timing file written
    (TIMING_COLUMNS: its seconds until it was ready, its own CPU, not its children's,
    which their jobs' timing files count, and its peak memory)."""
    from linecal.workflow import stage

    parent = os.getppid()
    _STARTED_ENV.update(os.environ)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the jobs; they end
    signal.signal(signal.SIGTERM, _raise_stop)
    t0 = time.perf_counter()
    jobs: dict[int, _Job] = {}  # by connection fd
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    ready_s = None
    try:
        modules, kernels = warm_up(figures, parent)
        _WARM_ENV_CHANGES.update(_changes(_STARTED_ENV, os.environ))
        import gc

        gc.collect()
        gc.freeze()  # the warm state left alone by the children's collections
        listener.bind(path + ".new")
        listener.listen(64)
        os.replace(path + ".new", path)  # the socket appears when the server is ready
        ready_s = stage.process_age_s()
        cpu_s, wall_s = _own_cpu_s(), time.perf_counter() - t0
        _log(f"ready in {wall_s:.2f} s ({cpu_s:.2f} s CPU): {modules} modules, {kernels} kernels")
        _loop(listener, jobs, parent)
    except _Stop:
        pass
    finally:
        for job in jobs.values():
            _kill(job)
        listener.close()
        _remove_folder(os.path.dirname(path))
        # its seconds are its warm-up's (it waits idle after), its CPU all of its own
        ready_s = ready_s if ready_s is not None else stage.process_age_s()
        stage.write_timing(timing_path, ready_s, _own_cpu_s(), stage.peak_rss_mb())
        _log(f"ended: {_own_cpu_s():.2f} s CPU of its own")
    return 0


def _own_cpu_s() -> float:
    """The server's own CPU (not its children's: each job's timing file counts its own)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    return own.ru_utime + own.ru_stime


def _log(message: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} warm: {message}", file=sys.stderr, flush=True)


def _loop(listener: socket.socket, jobs: dict, parent: int) -> None:
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(listener, selectors.EVENT_READ, None)
    while os.getppid() == parent:
        for key, _ in sel.select(POLL_S):
            if key.data is None:
                conn, _ = listener.accept()
                job = _take(conn, listener, jobs)
                if job is not None:
                    jobs[conn.fileno()] = job
                    sel.register(conn, selectors.EVENT_READ, ("conn", job))
                    sel.register(job.pidfd, selectors.EVENT_READ, ("child", job))
                continue
            kind, job = key.data
            if jobs.get(job.conn.fileno()) is not job:
                continue  # its child's end and its connection's in one round
            if kind == "conn":
                _kill(job)  # its job's process closed the connection: it is gone
            sel.unregister(job.conn)
            sel.unregister(job.pidfd)
            del jobs[job.conn.fileno()]
            _reap(job, answer=kind == "child")


def _take(conn: socket.socket, listener, jobs: dict) -> _Job | None:
    """Read one job's request and fork its child; None when refused (answered so)."""
    conn.settimeout(REQUEST_TIMEOUT_S)
    fds: list[int] = []
    try:
        sizes, fds, _, _ = socket.recv_fds(conn, 16, 3)
        sizes += _read(conn, 16 - len(sizes))
        n_head, n_body = int.from_bytes(sizes[:8], "little"), int.from_bytes(sizes[8:], "little")
        data = _read(conn, n_head + n_body)
        header = json.loads(data[:n_head])
        reason = _refusal(header, len(fds))
        if reason:
            _log(f"refused a job of rule {header.get('rule')}: {reason}")
            conn.sendall(b"R " + reason.encode() + b"\n")
            conn.close()
            return None
        sys.stdout.flush()
        sys.stderr.flush()
        server = os.getpid()
        pid = os.fork()
        if pid == 0:
            _child(server, conn, listener, jobs, fds, header, data[n_head:])  # never returns
        name = " ".join(filter(None, (header.get("rule"), header.get("job"))))
        job = _Job(pid, os.pidfd_open(pid), conn, name)
        try:
            conn.sendall(f"S {pid}\n".encode())
        except OSError:  # its job's process is gone already: so is its child
            _kill(job)
            _reap(job, answer=False)
            return None
        conn.settimeout(None)
        return job
    except (OSError, ValueError, json.JSONDecodeError) as e:
        _log(f"a request dropped: {e}")
        conn.close()
        return None
    finally:
        for fd in fds:
            os.close(fd)


def _read(conn: socket.socket, n: int) -> bytes:
    chunks, left = [], n
    while left:
        chunk = conn.recv(min(left, 1 << 20))
        if not chunk:
            raise OSError("the job's request ended early")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _refusal(header: dict, n_fds: int) -> str:
    """Why this server cannot run the job as its own process would; '' if it can."""
    if n_fds != 3:
        return "its standard streams did not arrive"
    if header.get("executable") != os.path.realpath(sys.executable):
        return f"another interpreter ({header.get('executable')})"
    if header.get("version") != sys.version:
        return "another Python version"
    if header.get("package") != _package_folder():
        return f"another linecal ({header.get('package')})"
    theirs, ours = start_environment(header.get("env", {})), start_environment(_STARTED_ENV)
    if theirs != ours:
        differ = sorted(k for k in theirs.keys() | ours.keys() if theirs.get(k) != ours.get(k))
        return f"another start-up environment ({', '.join(differ)})"
    return ""


def _changes(before, after) -> dict[str, str | None]:
    """The variables `after` set to another value than `before` (None: removed)."""
    changed: dict[str, str | None] = {k: v for k, v in after.items() if before.get(k) != v}
    changed.update({k: None for k in before if k not in after})
    return changed


def _package_folder() -> str:
    """The folder linecal is imported from (a server of another checkout refuses)."""
    import linecal

    return os.path.dirname(os.path.realpath(linecal.__file__))


def _kill(job: _Job) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(job.pid, signal.SIGKILL)


def _reap(job: _Job, answer: bool) -> None:
    """Wait for the child (ended, or killed just now) and, when its job still waits,
    send it the exit status and rusage."""
    _, wstatus, ru = os.wait4(job.pid, 0)
    os.close(job.pidfd)
    status = os.waitstatus_to_exitcode(wstatus)
    usage = {"utime": ru.ru_utime, "stime": ru.ru_stime, "maxrss_kb": ru.ru_maxrss}
    cpu_s = ru.ru_utime + ru.ru_stime
    _log(f"child {job.pid} (rule {job.rule}) ended: {status}, {cpu_s:.2f} s CPU")
    if answer:
        line = json.dumps({"status": status if status >= 0 else 1, "usage": usage})
        with contextlib.suppress(OSError):
            job.conn.sendall(b"D " + line.encode() + b"\n")
    job.conn.close()


def _child(server: int, conn, listener, jobs: dict, fds: list[int], header: dict, body: bytes):
    """The forked child of process `server`: the job's streams, folder, environment,
    then its script."""
    global _IN_CHILD
    status = 1
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != server:  # the server ended before the signal was set
            os._exit(1)
        listener.close()
        for job in jobs.values():
            job.conn.close()
            os.close(job.pidfd)
        conn.close()
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        _IN_CHILD = True
        os.chdir(header["cwd"])
        os.environ.clear()
        os.environ.update(header["env"])
        for key, value in _WARM_ENV_CHANGES.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        sys.path[:] = header["path"]
        sys.argv[:] = header["argv"]
        _fresh_process_state()
        status = _run_script(header["script"], body)
    finally:
        os._exit(status)


def _fresh_process_state() -> None:
    """What a new process has and a fork of the server shares: numpy's global random
    state (seeded from the system's entropy, as a new process seeds it)."""
    numpy = sys.modules.get("numpy")
    if numpy is not None and "numpy.random" in sys.modules:
        numpy.random.seed()


def _run_script(script: str, body: bytes) -> int:
    import atexit
    import runpy
    import traceback

    status = 0
    try:
        snakemake = pickle.loads(body)
        runpy.run_path(script, init_globals={"snakemake": snakemake}, run_name="__main__")
    except SystemExit as e:
        status = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        if e.code is not None and not isinstance(e.code, int):
            print(e.code, file=sys.stderr)
    except BaseException:
        traceback.print_exc()
        status = 1
    with contextlib.suppress(BaseException):
        atexit._run_exitfuncs()  # logging's shutdown among them, as at a process's exit
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    return status


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    figures = "--figures" in args
    path, timing_path = [a for a in args if a != "--figures"]
    return serve(path, timing_path, figures)


if __name__ == "__main__":  # the module's own globals, not __main__'s (`_IN_CHILD`)
    from linecal.workflow import warm

    sys.exit(warm.main())
