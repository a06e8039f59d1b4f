#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite on both store backends:
# every test on SQLite and, side by side with it, the tests that talk to a
# database (marker db) on PostgreSQL, in a database created for the run and
# dropped after it (its output is printed after the SQLite pass's).
#   scripts/test.sh [--db=both|sqlite|postgresql] [pytest args...]
# PostgreSQL: CALSVC_TEST_PG (default postgresql://postgres@127.0.0.1:5432/postgres);
# unreachable is a failure, never a skip.
# CALSVC_TEST_PROCS=N runs each pass in N processes (pytest-xdist, a file per
# process, the collection order kept: tests/conftest.py puts the longest files
# first); default 2, 0 for one process. CALSVC_TEST_BACKENDS_AT_ONCE=0 runs
# the two passes one after the other. Fresh clones, 2 cores (README): both
# passes side by side in 2 processes each, the longer (SQLite) pass 5 min 54 s -
# 5 min 58 s (.ci/run 6 min 17 s - 6 min 21 s); earlier code: side by side in one
# process each 8 min 10 s, one after the other 12 min 13 s.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh --test
db=both
args=()
for a in "$@"; do
  case "$a" in
    --db=*) db="${a#--db=}" ;;
    *) args+=("$a") ;;
  esac
done
pg_url="${CALSVC_TEST_PG:-postgresql://postgres@127.0.0.1:5432/postgres}"
if [[ $db != sqlite ]]; then
  if ! .venv/bin/python -c "import psycopg,sys; psycopg.connect(sys.argv[1], connect_timeout=10).close()" "$pg_url" 2>/tmp/calsvc-pg-check.$$; then
    echo "test.sh: PostgreSQL is not reachable at $pg_url (set CALSVC_TEST_PG); it is required for --db=$db:" >&2
    cat /tmp/calsvc-pg-check.$$ >&2; rm -f /tmp/calsvc-pg-check.$$
    exit 1
  fi
  rm -f /tmp/calsvc-pg-check.$$
fi
procs="${CALSVC_TEST_PROCS:-2}"
par=()
[[ $procs != 0 ]] && par=(-n "$procs" --dist loadfile --no-loadscope-reorder)
rc=0
case "$db" in
  sqlite|postgresql) exec .venv/bin/pytest --db="$db" "${par[@]}" "${args[@]}" ;;
  both)
    if [[ ${CALSVC_TEST_BACKENDS_AT_ONCE:-1} == 1 ]]; then
      # the two passes side by side (the PostgreSQL pass's output is printed after the SQLite pass's)
      pg_log=$(mktemp /tmp/calsvc-pg-pass.XXXXXX)
      pg_tmp=$(mktemp -d /tmp/calsvc-pg-pass-tmp.XXXXXX)  # its own pytest temp root
      .venv/bin/pytest --db=postgresql --basetemp="$pg_tmp/t" "${par[@]}" "${args[@]}" > "$pg_log" 2>&1 &
      pg_pid=$!
      .venv/bin/pytest --db=sqlite "${par[@]}" "${args[@]}" || rc=$?
      pg_rc=0; wait "$pg_pid" || pg_rc=$?
      echo "==================== the PostgreSQL pass (run alongside) ===================="
      cat "$pg_log"; rm -rf "$pg_log" "$pg_tmp"
      exit $((rc ? rc : pg_rc))
    fi
    .venv/bin/pytest --db=sqlite "${par[@]}" "${args[@]}" || rc=$?
    .venv/bin/pytest --db=postgresql "${par[@]}" "${args[@]}" || rc=$((rc ? rc : $?))
    exit $rc ;;
  *) echo "test.sh: --db must be both, sqlite or postgresql" >&2; exit 2 ;;
esac
