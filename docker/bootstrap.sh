#!/usr/bin/env bash
# One-shot: build the demo models (scripts/serve.sh's) into the models volume when it has none, and seed the
# service's clip store with the demonstrator's play clips (a copy: the api writes to it).
#   MODELS (default /models/demo), STORE (default /store), DEMONSTRATOR (default sphere-easy)
set -euo pipefail
cd "$(dirname "$0")/.."
MODELS=${MODELS:-/models/demo}
STORE=${STORE:-/store}
DEMONSTRATOR=${DEMONSTRATOR:-sphere-easy}

# results.json is written last: a manifest alone may be an interrupted run (reproduce resumes it).
if [ ! -f "$MODELS/results.json" ]; then
  echo "[bootstrap] no models in $MODELS: rhyme reproduce --preset demo (about 12 minutes on 2 cores)"
  START=$SECONDS
  .venv/bin/rhyme reproduce --preset demo --out "$MODELS"
  echo "[bootstrap] demo models built in $(( SECONDS - START )) s"
else
  echo "[bootstrap] models present: $MODELS/manifest.json"
fi

if [ ! -d "$STORE/$DEMONSTRATOR" ]; then
  SOURCE=$(.venv/bin/python -c 'import json, sys; print(json.load(open(sys.argv[1]))["stores"][sys.argv[2]])' \
    "$MODELS/manifest.json" "$DEMONSTRATOR")
  echo "[bootstrap] seeding $STORE/$DEMONSTRATOR from $SOURCE"
  mkdir -p "$STORE"
  cp -a "$SOURCE" "$STORE/$DEMONSTRATOR.tmp" && mv "$STORE/$DEMONSTRATOR.tmp" "$STORE/$DEMONSTRATOR"
fi
echo "[bootstrap] ok"
