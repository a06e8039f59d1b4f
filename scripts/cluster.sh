#!/usr/bin/env bash
# Several machines, shown on this one: 2 API servers (two ports) and 3 worker
# processes on one PostgreSQL database with one shared blob dir, then
# `calsvc demo --url` against each API server. Ctrl-C (or the end of the
# demos with --demo-only) stops everything this script started.
#   scripts/cluster.sh [--keep]      --keep: leave the cluster running after the demos
# Settings: CALSVC_DATABASE_URL (default postgresql://postgres@127.0.0.1:5432/calsvc_cluster,
# created if missing), CALSVC_CLUSTER_DIR (default ./var-cluster: the shared data dir),
# CALSVC_CLUSTER_PORTS (default "8101 8102").
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
keep=0
[[ "${1:-}" == "--keep" ]] && keep=1
export CALSVC_DATABASE_URL="${CALSVC_DATABASE_URL:-postgresql://postgres@127.0.0.1:5432/calsvc_cluster}"
dir="${CALSVC_CLUSTER_DIR:-./var-cluster}"
export CALSVC_BLOB_DIR="${CALSVC_BLOB_DIR:-$dir/blobs}"   # every host mounts this one
read -r -a ports <<< "${CALSVC_CLUSTER_PORTS:-8101 8102}"
mkdir -p "$dir/logs"
calsvc=.venv/bin/calsvc

# the database itself (a DBA's job in production)
.venv/bin/python - "$CALSVC_DATABASE_URL" <<'PY'
import sys, psycopg
from psycopg import sql
url = sys.argv[1].split("?")[0]
base, name = url.rsplit("/", 1)
try:
    psycopg.connect(url, connect_timeout=10).close()
except psycopg.OperationalError as e:
    if "does not exist" not in str(e):
        sys.exit(f"cluster.sh: PostgreSQL not reachable at {url}: {e}")
    with psycopg.connect(base + "/postgres", autocommit=True, connect_timeout=10) as c:
        c.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
    print(f"cluster.sh: created database {name}")
PY

# 1. the schema, once, before any server or worker starts
"$calsvc" migrate --data-dir "$dir"
token=$("$calsvc" keys create --data-dir "$dir" --scope admin --label cluster-demo | tail -n 1)

pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
}
trap cleanup EXIT INT TERM

# 2. API servers with no embedded workers (the data dir is shared: its secrets/ sign report links)
for port in "${ports[@]}"; do
  "$calsvc" serve --data-dir "$dir" --host 127.0.0.1 --port "$port" --workers 0 >"$dir/logs/api-$port.log" 2>&1 &
  pids+=($!)
done
# 3. worker processes: procrastinate workers on the same database
for i in 1 2 3; do
  "$calsvc" worker --data-dir "$dir" --concurrency 1 >"$dir/logs/worker-$i.log" 2>&1 &
  pids+=($!)
done
for port in "${ports[@]}"; do
  for _ in $(seq 1 120); do
    curl -fs "http://127.0.0.1:$port/healthz" >/dev/null 2>&1 && break
    sleep 1
  done
done
echo "cluster.sh: API on ports ${ports[*]}, 3 workers, logs in $dir/logs"

# 4. a demo job through each API server
rc=0
for port in "${ports[@]}"; do
  "$calsvc" demo --url "http://127.0.0.1:$port" --token "$token" --views 10 --data-dir "$dir/demo-$port" || rc=1
done
if [[ $keep == 1 ]]; then
  echo "cluster.sh: running (Ctrl-C stops)"
  wait
fi
exit $rc
