#!/usr/bin/env bash
# Set up (if needed) and start the RHyME service with a working model on http://HOST:PORT
# (default 127.0.0.1:8000). The first run builds the demo model set (`rhyme reproduce --preset
# demo`: a small dataset, the sphere-easy encoder and its RHyME-OT policy; ~12 min on 2 cores)
# into artifacts/demo; later runs start at once.
#   MANIFEST      models to serve (default artifacts/demo/manifest.json, built if missing)
#   DEMONSTRATOR  whose encoder/policy/store to load (default sphere-easy); MODE (default rhyme-ot)
#   STORE         clip store (default: the manifest's play store of the demonstrator)
set -euo pipefail
cd "$(dirname "$0")/.."
RHYME_SKIP_BROWSER=1 bash scripts/setup.sh  # serving needs no browser (the tests install one)
export MUJOCO_GL=egl
HOST=${HOST:-127.0.0.1}
PORT=${PORT:-8000}
MODELS=artifacts/demo
MANIFEST=${MANIFEST:-$MODELS/manifest.json}
DEMONSTRATOR=${DEMONSTRATOR:-sphere-easy}
MODE=${MODE:-rhyme-ot}

# results.json is written last: a manifest alone may be an interrupted run (reproduce resumes it).
if [ "$MANIFEST" = "$MODELS/manifest.json" ] && [ ! -f "$MODELS/results.json" ]; then
  echo "[serve] no models yet: building the demo set into $MODELS (rhyme reproduce --preset demo):"
  echo "[serve]   54 robot episodes + 42 sphere-easy play clips, a 450-step encoder, a 2400-step"
  echo "[serve]   RHyME-OT policy, 3 evaluation rollouts; about 12 minutes on 2 cores (resumes if stopped)"
  START=$SECONDS
  .venv/bin/rhyme reproduce --preset demo --out "$MODELS"
  echo "[serve] demo models built in $(( (SECONDS - START) / 60 )) min $(( (SECONDS - START) % 60 )) s;" \
    "what they do: $MODELS/REPORT.md"
fi

STORE_ARGS=()
if [ -n "${STORE:-}" ]; then
  mkdir -p "$STORE"
  STORE_ARGS=(--store "$STORE")
fi
echo "[serve] RHyME service on http://$HOST:$PORT  (docs: http://$HOST:$PORT/docs; models: $MANIFEST, $DEMONSTRATOR, $MODE)"
exec .venv/bin/rhyme serve --host "$HOST" --port "$PORT" --manifest "$MANIFEST" --demonstrator "$DEMONSTRATOR" --mode "$MODE" "${STORE_ARGS[@]}"
