# linecal: build, run and test entry points (GNU make).
#
#   make run                 bootstrap .venv if needed, then run the workflow
#   make plan                what a run would do (a dry run), without running it
#   make test                bootstrap .venv if needed, then lint + pytest (not the timing tests)
#   make bench               the timing tests and benchmarks, their figures printed
#   make docs                the docs' generated tables from what results/ holds
#   make check SESSION=DIR   check one session directory before a run (linecal-check)
#   make import ARGS="..."   a session directory from a rig's own frames and motion log
#   make audit               audit every result against its provenance; prints the verdict
#   make figures             every session's figures (make run draws them too, by default)
#   make report              results/report.html (snakemake --report), after any run
#   make help                list all targets and variables
#
# The environment of record is env/requirements.lock (pinned, hashed). The venv
# is built from it with uv (installed from PyPI into the venv itself, so nothing
# but a Python >= 3.12 is needed on the machine; uv never downloads a Python).
# Bytecode is compiled at install time (uv does not by default): every job is a
# new Python process, and with PYTHONDONTWRITEBYTECODE set nothing is cached
# later, so each job would compile scipy, mrcal, matplotlib from source again.

.DEFAULT_GOAL := run

VENV      := .venv
BIN       := $(VENV)/bin
STAMP     := $(VENV)/.installed
LOCK      := env/requirements.lock
LOCK_IN   := env/requirements.in
OVERRIDES := env/overrides.txt

# Python version the lock was compiled for (from its header), and the uv pinned
# in the lock if it pins one.
LOCK_PY    := $(or $(shell sed -n 's/.*--python-version \([0-9][0-9.]*\).*/\1/p' $(LOCK) 2>/dev/null | head -n 1),3.12)
UV_VERSION := $(or $(shell sed -n 's/^uv==\([^ ;\\]*\).*/\1/p' $(LOCK) 2>/dev/null | head -n 1),0.13.14)

CORES       ?= 2
ARGS        ?=
SESSION     ?=
WORKDIR     ?= .
# a run of another data root names its own results folder (ARGS="--config data_dir=lab
# results_dir=lab-results"): the audit and the report then read and write that one
ARGS_RESULTS := $(patsubst results_dir=%,%,$(filter results_dir=%,$(subst ',,$(subst ",,$(ARGS)))))
RESULTS     ?= $(or $(lastword $(ARGS_RESULTS)),results)
DATA        ?= data
REPORT      ?= $(RESULTS)/report.html
PYTEST_ARGS ?=
# pytest's workers (pytest-xdist): a module's tests that share a module-scoped set-up
# on one worker (tests/conftest.py); none with TEST_JOBS=0 or PYTEST_ARGS="-p no:xdist"
TEST_JOBS   ?= $(CORES)
TEST_WORKERS := $(if $(findstring no:xdist,$(PYTEST_ARGS)),,-n $(TEST_JOBS) --dist loadgroup)
LOCK_ARGS   ?=

UV_ENV := UV_PYTHON_DOWNLOADS=never VIRTUAL_ENV=$(CURDIR)/$(VENV)

# Is there a working venv already?
VENV_OK := $(shell $(BIN)/python -c 'import sys; sys.exit(sys.version_info < (3, 12))' >/dev/null 2>&1 && echo yes)

# Resolve the base interpreter once, and only when a venv has to be created
# for the goals asked for. `override` so that `make PYTHON=...` is validated by
# the finder too (a PYTHON that does not work is reported and skipped).
NO_VENV_GOALS := help clean distclean
ifeq ($(VENV_OK),)
ifneq ($(filter-out $(NO_VENV_GOALS),$(or $(MAKECMDGOALS),$(.DEFAULT_GOAL))),)
override PYTHON := $(shell PYTHON='$(PYTHON)' bash env/find-python.sh $(LOCK_PY))
PYTHON_RESOLVED := yes
ifeq ($(PYTHON),)
$(error No Python >= 3.12 found to create $(VENV) (see the message above). Install one \
  (Ubuntu 24.04 / Debian 13: apt install python3 python3-venv; older: pyenv install 3.12) \
  or name it: make PYTHON=/path/to/python3.12)
endif
endif
# A venv that does not run must be rebuilt whatever its stamp says.
$(STAMP): FORCE
endif

.PHONY: run plan test lint check import audit figures report bench bench-realism docs lock venv clean distclean help FORCE

## run: run the workflow (extra Snakemake arguments: ARGS="...", e.g. ARGS=--verbose for Snakemake's full console; cores: CORES=2)
run: $(STAMP)
	$(BIN)/snakemake --cores $(CORES) $(ARGS)

## plan: what `make run` would do: the jobs per rule, nothing run (ARGS as for run)
plan: $(STAMP)
	$(BIN)/snakemake --cores $(CORES) --dry-run $(ARGS)

## check: check one session directory before a run (SESSION=data/<path>)
check: $(STAMP)
	@test -n "$(SESSION)" || { echo "usage: make check SESSION=data/<session path>" >&2; exit 2; }
	$(BIN)/linecal-check $(SESSION)

## import: write a session directory from a rig's own files (ARGS="OUT --captures DIR --log LOG.csv --bits 12 ..."; see linecal-import --help)
import: $(STAMP)
	@test -n "$(ARGS)" || { echo "usage: make import ARGS=\"data/<session path> --captures FRAMES --log LOG.csv --bits N ...\" (linecal-import --help)" >&2; exit 2; }
	$(BIN)/linecal-import $(ARGS)

## audit: check every result against its inputs; prints the verdict and the next step (report: results/audit/audit.md; fails unless all ok)
audit: $(STAMP)
	@cd $(WORKDIR) && $(CURDIR)/$(BIN)/linecal-audit $(RESULTS) --report $(RESULTS)/audit/audit.md \
	  --table $(RESULTS)/audit/audit.csv $(if $(wildcard $(WORKDIR)/$(DATA)),--data-dir $(DATA)); rc=$$?; \
	case $$rc in \
	  0) echo "audit: every result matches its inputs (details: $(RESULTS)/audit/audit.md)";; \
	  1) echo "audit: not every result matches its inputs; each file and why: $(RESULTS)/audit/audit.md" >&2;; \
	  *) echo "audit: nothing audited; next: make run first" >&2;; \
	esac; exit $$rc

## figures: draw every session's four figures and the two across sessions (snakemake figures; `make run` draws them too unless config session_figures: false)
figures: $(STAMP)
	$(BIN)/snakemake --cores $(CORES) figures $(ARGS)

## report: the HTML report of what the results folder holds now, after any run (REPORT=results/report.html; with ARGS="--config results_dir=DIR", DIR/report.html)
report: $(STAMP)
	@$(BIN)/snakemake --report $(REPORT) $(ARGS) && echo "report: $(REPORT) (one file; open it in a browser)"

## bench: the timing tests (pytest marker bench, not in make test: the speed benchmark's quick mode end to end), then edge extraction's throughput on one core, printed (benchmarks/bench_edges.py; the full speed benchmark: snakemake --cores 2 benchmark_speed)
bench: $(STAMP)
	$(BIN)/python -m pytest -q -m bench $(PYTEST_ARGS)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m benchmarks.bench_edges speed --repeats 3

## docs: the docs' generated tables (docs/results.md, docs/benchmarks/*.md; benchmarks/docpages.py) from what results/ holds now (snakemake docs); it runs nothing else: make run and the benchmarks first
docs: $(STAMP)
	$(BIN)/snakemake --cores 1 docs $(ARGS)

## bench-realism: the randomised realism suite (benchmarks/realism.py: 200 observation-level and 40 rendered sessions of random rigs, about 40 min on 2 cores); its summary into docs/benchmarks/accuracy.md (ARGS="--observed N --rendered N")
bench-realism: $(STAMP)
	$(BIN)/python -m benchmarks.realism --jobs $(CORES) --doc docs/benchmarks/accuracy.md $(ARGS)

## test: lint, then pytest on 2 workers (pytest-xdist; TEST_JOBS=N workers, 0: one process; extra pytest arguments: PYTEST_ARGS="...")
test: lint
	$(BIN)/python -m pytest -q $(TEST_WORKERS) $(PYTEST_ARGS)

## lint: ruff, snakefmt --check, snakemake --lint
lint: $(STAMP)
	$(BIN)/ruff check $(wildcard src scripts tests benchmarks)
	@smk="$(wildcard Snakefile rules)"; \
	if [ -n "$$smk" ]; then \
	  echo "$(BIN)/snakefmt --check $$smk"; $(BIN)/snakefmt --check $$smk; \
	else echo "no Snakefile or rules/ yet: skipping snakefmt"; fi
	@if [ -f Snakefile ]; then \
	  echo "$(BIN)/snakemake --lint (both session_jobs modes)"; $(BIN)/snakemake --lint && \
	  $(BIN)/snakemake --lint --config session_jobs=stages; \
	else echo "no Snakefile yet: skipping snakemake --lint"; fi

## venv: create/refresh .venv from the lock (done automatically by run/test)
venv: $(STAMP)

# (re)built when the lock, this recipe or the package metadata changes; the
# linecal package itself is installed editable (src/linecal), so code edits need no reinstall
$(STAMP): $(LOCK) Makefile pyproject.toml
	@if ! $(BIN)/python -c 'import sys; sys.exit(sys.version_info < (3, 12))' >/dev/null 2>&1; then \
	  py='$(if $(PYTHON_RESOLVED),$(PYTHON))'; \
	  if [ -z "$$py" ]; then py=$$(PYTHON='$(PYTHON)' bash env/find-python.sh $(LOCK_PY)) || exit 1; fi; \
	  echo "creating $(VENV) with $$py"; \
	  "$$py" -m venv $(VENV) || exit 1; \
	fi
	@if $(BIN)/python -m pip install --disable-pip-version-check -q "uv==$(UV_VERSION)" \
	     && $(BIN)/uv --version >/dev/null 2>&1; then \
	  echo "$(UV_ENV) $(BIN)/uv pip sync --require-hashes --compile-bytecode $(LOCK)"; \
	  $(UV_ENV) $(BIN)/uv pip sync --require-hashes --compile-bytecode $(LOCK) || exit 1; \
	  echo "$(UV_ENV) $(BIN)/uv pip install --no-deps --no-build-isolation -e ."; \
	  $(UV_ENV) $(BIN)/uv pip install -q --no-deps --no-build-isolation -e . || exit 1; \
	else \
	  echo "uv unavailable: falling back to pip"; \
	  $(BIN)/python -m pip install --disable-pip-version-check --no-deps --require-hashes -r $(LOCK) || exit 1; \
	  $(BIN)/python -m pip install --disable-pip-version-check --no-deps --no-build-isolation -e . || exit 1; \
	fi
	@touch $@

## lock: re-resolve env/requirements.lock from requirements.in + overrides.txt (maintainers; LOCK_ARGS=--upgrade)
lock: $(STAMP)
	@test -x $(BIN)/uv || { echo "error: $(BIN)/uv is missing (pip install uv into $(VENV))" >&2; exit 1; }
	$(UV_ENV) $(BIN)/uv pip compile $(LOCK_IN) --overrides $(OVERRIDES) --python-version 3.12 --generate-hashes $(LOCK_ARGS) -o $(LOCK)

## clean: remove workflow outputs (results/, .snakemake/, generated data/synthetic/) and tool caches
clean:
	rm -rf results .snakemake data/synthetic .pytest_cache .ruff_cache src/*.egg-info build
	find src scripts tests benchmarks -name __pycache__ -type d -prune -exec rm -rf {} + 2>/dev/null || true

## distclean: clean, and remove .venv
distclean: clean
	rm -rf $(VENV)

## help: this list
help:
	@echo "linecal make targets:"
	@sed -n 's/^## \([a-z][a-z-]*\): /  \1\t/p' $(MAKEFILE_LIST) | expand -t 17 | fold -s -w 100 | sed '2,$$s/^\([^ ]\)/                 \1/' 
	@echo "variables: PYTHON (base interpreter for a new venv; else env/find-python.sh picks one),"
	@echo "           CORES=$(CORES), ARGS, SESSION, REPORT, PYTEST_ARGS, TEST_JOBS=$(TEST_JOBS), LOCK_ARGS;"
	@echo "           audit: WORKDIR=$(WORKDIR) (where Snakemake ran), RESULTS=$(RESULTS), DATA=$(DATA) (below it);"
	@echo "           lock is for Python $(LOCK_PY), uv $(UV_VERSION)"

FORCE:

# --- tools beside the workflow (issue 24; docs/tools.md) ---------------------------
.PHONY: plan-capture align verify drift export
CAL ?=

## plan-capture: predicted 1-sigma of fx, u0, k1, k2 for a planned setup and what to change (ARGS="--lens 16mm --distances 1000 2000 --target-fx-pct 0.005"; linecal-plan --help)
plan-capture: $(STAMP)
	$(BIN)/linecal-plan $(ARGS)

## align: stripe centre, board yaw, exposure and focus from one capture row (ARGS="data/<path>/session.yaml --png ROWS.png" or "--watch FILE"; linecal-align --help)
align: $(STAMP)
	@test -n "$(ARGS)" || { echo "usage: make align ARGS=\"data/<path>/session.yaml --png ROWS.png\"" >&2; exit 2; }
	$(BIN)/linecal-align $(ARGS)

## verify: a new session against a calibration, its intrinsics held (ARGS="results/sessions/<cal> data/<new session>"; linecal-verify --help)
verify: $(STAMP)
	@test -n "$(ARGS)" || { echo "usage: make verify ARGS=\"results/sessions/<calibration> data/<new session>\"" >&2; exit 2; }
	$(BIN)/linecal-verify $(ARGS)

## drift: every lens's history over its sessions, k = 2 bands and a verdict (figures and JSON in results/drift; RESULTS=...)
drift: $(STAMP)
	$(BIN)/linecal-drift $(RESULTS) --figures $(RESULTS)/drift --json $(RESULTS)/drift/drift.json $(ARGS)

## export: the hand-over files of one calibration (CAL=results/sessions/<path> or results/mounts/<id>): pixel-to-angle table, resampling LUT, OpenCV YAML, covariance JSON
export: $(STAMP)
	@test -n "$(CAL)" || { echo "usage: make export CAL=results/sessions/<path>" >&2; exit 2; }
	$(BIN)/linecal-export $(CAL) $(ARGS)
