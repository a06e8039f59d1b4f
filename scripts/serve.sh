#!/usr/bin/env bash
# Set up (if needed) and start the service on its embedded default:
# FastAPI under uvicorn, local worker processes, SQLite + blobs under ./var.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
exec .venv/bin/calsvc serve "$@"
