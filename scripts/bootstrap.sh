#!/usr/bin/env bash
# Idempotent set-up for a fresh machine: Python 3.12 venv at .venv with the
# project (and, with --test, its test extra and headless Chromium).
# Safe to run again; fast when everything is already there.
set -euo pipefail
cd "$(dirname "$0")/.."

want_test=0
[[ "${1:-}" == "--test" ]] && want_test=1

find_python() {
  local cands=()
  if command -v pyenv >/dev/null 2>&1; then
    local p; p=$(pyenv root)/versions
    for v in "$p"/3.12.* "$p"/3.13.*; do [[ -x "$v/bin/python" ]] && cands+=("$v/bin/python"); done
  fi
  for c in python3.12 python3.13; do command -v "$c" >/dev/null 2>&1 && cands+=("$(command -v "$c")"); done
  for c in "${cands[@]}"; do
    if "$c" -c 'import sys; sys.exit(0 if (3,12) <= sys.version_info[:2] < (3,14) else 1)' 2>/dev/null; then
      echo "$c"; return 0
    fi
  done
  return 1
}

PY=$(find_python) || { echo "bootstrap: need CPython 3.12 or 3.13 (mrcal ships wheels for 3.12+ only)" >&2; exit 1; }
"$PY" -m uv --version >/dev/null 2>&1 || "$PY" -m pip install --quiet uv
export UV_PYTHON_DOWNLOADS=never
extras=()
[[ $want_test == 1 ]] && extras=(--extra test)
# Bytecode compiled once here: this machine kind sets PYTHONDONTWRITEBYTECODE=1, so without it every
# Python process (each server, worker, CLI call of the suite) compiled ~500 modules from source again:
# `calsvc keys create` took 2.4-3.0 s, 0.6 s compiled (load ~7). uv skips what is compiled already.
"$PY" -m uv sync --quiet --python "$PY" --compile-bytecode "${extras[@]}"
.venv/bin/python -m compileall -q -j 0 calib service worker store report

if [[ $want_test == 1 ]] && ! { command -v chromium && command -v chromedriver; } >/dev/null 2>&1; then
  # Browser tests open the HTML report in Debian's headless Chromium and
  # drive the web console through chromedriver (selenium).
  if [[ $(id -u) == 0 ]]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null
  else
    echo "bootstrap: chromium or chromedriver missing; install them (apt-get install chromium chromium-driver)" \
         "for the browser tests" >&2
  fi
fi
