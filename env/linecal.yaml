# linecal conda environment (mirror of env/requirements.lock; not used at run time).
#
# The workflow does NOT use conda when it runs: Snakemake ignores the rules'
# `conda: "../env/linecal.yaml"` directives unless called with `--sdm conda`;
# `make run` / `make test` use the venv (.venv) built from env/requirements.lock.
# This file exists because `snakemake --lint` requires every non-run rule to
# name a conda env or container, and for users who prefer conda.
# The lock (pinned and hashed, all transitive dependencies) is the environment
# of record; this file pins only the top-level packages of env/requirements.in,
# at the versions in the lock. Keep them in step after `make lock`.
#
# Caveat: mrcal's package metadata requires pyfltk (GUI only), which usually
# fails to build from PyPI, so pip's resolver may fail on this file. The
# reliable conda route is the lock itself, with no dependency resolution:
#   conda create -n linecal python=3.12 pip
#   conda run -n linecal pip install --no-deps --require-hashes -r env/requirements.lock
name: linecal
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python=3.12
  - pip
  - pip:
      - mrcal==2.5.2.post1
      - numpysane==0.45
      - gnuplotlib==0.47
      - shapely==2.2.0
      - numpy==2.5.5
      - scipy==1.18.1
      - opencv-python-headless==5.1.0.95
      - numba==0.68.1
      - isal==1.9.1
      - snakemake==9.27.1
      - snakemake-executor-plugin-slurm==2.8.0
      - pyyaml==6.0.4
      - jsonschema==4.26.0
      - matplotlib==3.11.2
      - pygments==2.21.0
      - pytest==9.2.0
      - pytest-xdist==3.9.0
      - hypothesis==6.173.2
      - ruff==0.17.7
      - snakefmt==2.1.0
      - setuptools==84.2.1
