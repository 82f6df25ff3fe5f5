#!/usr/bin/env bash
# Creates .venv (if missing) and installs the project with its test extras.
# Quiet on success, so that the job's own output is what a newcomer sees; on failure it prints
# the whole install log (also kept in .venv/setup.log).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
log=.venv/setup.log
# the extra 'mavproxy' without its GUI dependencies (pyproject.toml says why)
mavproxy=$(.venv/bin/python -c 'import tomllib; print(" ".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["mavproxy"]))')
if ! { .venv/bin/python -m pip install -q --upgrade pip &&
       .venv/bin/python -m pip install -q -e ".[test]" &&
       .venv/bin/python -m pip install -q --no-deps $mavproxy; } >"$log" 2>&1; then
  cat "$log" >&2
  echo "setup: installing the project into .venv failed (log above, also in $log)" >&2
  exit 1
fi
# our sources' bytecode now: the generated dialect (protocol/mavlink_vamex.py) is 1.8 MB of Python,
# which every process would otherwise compile at import where the environment forbids writing
# bytecode (PYTHONDONTWRITEBYTECODE): 0.3 s and 60 MB of peak memory per process
.venv/bin/python -m compileall -q protocol simulator flightsw groundstation sitl campaign >/dev/null
# our dialect where pymavlink's own tools look for it: mavlogdump.py --dialect vamex (protocol/pymavlink_dialect.py)
.venv/bin/python -m protocol.pymavlink_dialect install ||
  echo "setup: continuing without it; only pymavlink's tools miss our messages" >&2
# compile the numba code once per source tree (sitl/warm_cache.py), so that no program or test
# pays a minute of compiling at its start
.venv/bin/python -m sitl.warm_cache
