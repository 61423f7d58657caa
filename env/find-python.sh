#!/usr/bin/env bash
# Print the absolute path of the first Python >= 3.12 that actually runs.
#
# Usage: env/find-python.sh [PREFERRED]     e.g. env/find-python.sh 3.12
#
# Candidates, in order: $PYTHON, python3.13, python3.12, python3 (from PATH),
# pyenv's installs ($(pyenv root)/versions/3.1[2-9]*/bin/python3, newest
# first, then `pyenv latest` / `pyenv prefix` lookups), /usr/bin/python3.1[2-9].
# Every candidate is *run*: pyenv shims that exit 127 (e.g. python3.12 with no
# PYENV_VERSION) and interpreters that are too old are skipped silently.
# A candidate must also be able to create a venv (has the venv and ensurepip
# modules; Debian/Ubuntu ship those separately as python3-venv).
#
# With PREFERRED (a major.minor such as 3.12, the version the lock was compiled
# for), the first candidate of exactly that version wins if there is one;
# otherwise, and without the argument, the first candidate >= 3.12 wins.
#
# Prints the interpreter's real executable (sys._base_executable when the
# candidate is itself inside a venv) on stdout; diagnostics go to stderr.
# Exit 1 when none is found.
set -u

preferred="${1:-}"

probe='import sys
if sys.version_info < (3, 12):
    sys.exit(3)
try:
    import venv, ensurepip  # noqa: F401
except ImportError:
    sys.exit(4)
import os
exe = sys.executable
if sys.prefix != sys.base_prefix:
    exe = getattr(sys, "_base_executable", None) or exe
print("%d.%d %s" % (sys.version_info[0], sys.version_info[1], os.path.abspath(exe)))'

candidates=()
add() { [ -n "$1" ] && candidates+=("$1"); }

# 1. Explicit choice (taken as is if it works, whatever PREFERRED says).
add "${PYTHON:-}"

# 2. PATH.
for name in python3.13 python3.12 python3; do
    add "$(command -v "$name" 2>/dev/null)"
done

# 3. pyenv installs (with pyenv on PATH or not).
roots=()
if command -v pyenv >/dev/null 2>&1; then
    r=$(pyenv root 2>/dev/null </dev/null) && [ -n "$r" ] && roots+=("$r")
fi
roots+=("${PYENV_ROOT:-$HOME/.pyenv}")
for root in "${roots[@]}"; do
    [ -d "$root/versions" ] || continue
    # Newest first in version order (3.13.0, 3.12.10, 3.12.9, ...).
    while IFS= read -r d; do
        add "$d/bin/python3"
    done < <(for d in "$root"/versions/3.1[2-9]*; do
                 [ -d "$d" ] && printf '%s\n' "$d"
             done | sort -V -r)
done
if command -v pyenv >/dev/null 2>&1; then
    for minor in 3.19 3.18 3.17 3.16 3.15 3.14 3.13 3.12; do
        v=$(pyenv latest "$minor" 2>/dev/null </dev/null) || continue
        p=$(pyenv prefix "$v" 2>/dev/null </dev/null) || continue
        add "$p/bin/python3"
    done
fi

# 4. System interpreters not on PATH under their plain names.
while IFS= read -r p; do
    [ -x "$p" ] && add "$p"
done < <(printf '%s\n' /usr/bin/python3.1[2-9] | sort -V -r)

# Run the candidates in order.
first=""
seen_no_venv=""
explicit="${PYTHON:-}"
for cand in "${candidates[@]}"; do
    out=$("$cand" -c "$probe" 2>/dev/null </dev/null)
    rc=$?
    if [ "$rc" -eq 4 ]; then
        seen_no_venv="$cand"
    elif [ "$rc" -eq 0 ] && [ -n "$out" ] && [ -x "${out#* }" ]; then
        ver="${out%% *}"
        exe="${out#* }"
        # An explicit $PYTHON that works always wins over the preference.
        if [ -n "$explicit" ] || [ -z "$preferred" ] || [ "$ver" = "$preferred" ]; then
            printf '%s\n' "$exe"
            exit 0
        fi
        [ -n "$first" ] || first="$exe"
    fi
    if [ -n "$explicit" ]; then
        echo "find-python: PYTHON=$PYTHON does not run as Python >= 3.12 (with venv); trying others" >&2
        explicit=""
    fi
done

if [ -n "$first" ]; then
    echo "find-python: no Python $preferred found; using $first" >&2
    printf '%s\n' "$first"
    exit 0
fi

{
    echo "find-python: no working Python >= 3.12 (with the venv module) was found."
    if [ -n "$seen_no_venv" ]; then
        echo "  $seen_no_venv is new enough but cannot create venvs: install python3-venv"
        echo "  (e.g. 'apt install python3-venv' or 'apt install python3.12-venv')."
    fi
    echo "  Ubuntu 24.04 / Debian 13:  apt install python3 python3-venv"
    echo "  older systems:             pyenv install 3.12   (https://github.com/pyenv/pyenv)"
    echo "  or name one explicitly:    make PYTHON=/path/to/python3.12"
} >&2
exit 1
