#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite on both store backends:
# every test on SQLite, then the tests that talk to a database (marker db)
# on PostgreSQL, in a database created for the run and dropped after it.
#   scripts/test.sh [--db=both|sqlite|postgresql] [pytest args...]
# PostgreSQL: CALSVC_TEST_PG (default postgresql://postgres@127.0.0.1:5432/postgres);
# unreachable is a failure, never a skip.
# Tests run in CALSVC_TEST_PROCS parallel processes (pytest-xdist, default 3:
# most tests wait on servers, workers and subprocesses, so 3 fill 2 cores),
# a file per process at a time (module fixtures are built once), in collection
# order (tests/conftest.py puts the files with slow tests first); 0 = serial.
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
procs="${CALSVC_TEST_PROCS:-3}"
par=()
[[ $procs != 0 ]] && par=(-n "$procs" --dist loadfile --no-loadscope-reorder)
rc=0
case "$db" in
  sqlite|postgresql) exec .venv/bin/pytest --db="$db" "${par[@]}" "${args[@]}" ;;
  both)
    .venv/bin/pytest --db=sqlite "${par[@]}" "${args[@]}" || rc=$?
    .venv/bin/pytest --db=postgresql "${par[@]}" "${args[@]}" || rc=$((rc ? rc : $?))
    exit $rc ;;
  *) echo "test.sh: --db must be both, sqlite or postgresql" >&2; exit 2 ;;
esac
