#!/usr/bin/env bash
# Set up (if needed) and start the RHyME service on http://HOST:PORT (default 127.0.0.1:8000).
# State lives under ./artifacts (git-ignored): the play-clip store and, once built, models.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=egl
HOST=${HOST:-127.0.0.1}
PORT=${PORT:-8000}
STORE=${STORE:-artifacts/store}
mkdir -p "$STORE"
echo "[serve] RHyME service on http://$HOST:$PORT  (docs: http://$HOST:$PORT/docs, store: $STORE)"
exec .venv/bin/rhyme serve --store "$STORE" --host "$HOST" --port "$PORT"
