#!/usr/bin/env bash
# The README's quickstart, command for command, against a running service (`bash
# scripts/serve.sh` in another terminal). URL, DATA, RHYME and PY say where things are;
# the defaults are what serve.sh builds. Files land in the current folder.
set -euo pipefail
URL=${URL:-http://127.0.0.1:8000}
DATA=${DATA:-artifacts/demo/data}
RHYME=${RHYME:-.venv/bin/rhyme}
PY=${PY:-.venv/bin/python}
# --- quickstart (README) ---
"$RHYME" data export-video "$DATA" --split eval --demonstrator sphere-easy --index 0 --out prompt.mp4
curl -sf "$URL/healthz"; echo                                   # which encoder / policy / mode is loaded
curl -sf -F video=@prompt.mp4 -F return_video=true "$URL/act" -o act.json   # 400 steps (32 s of sim)
"$PY" -c 'import json; a = json.load(open("act.json")); print(a["steps"], "steps, completed", a["completed_tasks"])'
curl -sf "$("$PY" -c 'import json; print(json.load(open("act.json"))["video_url"])')" -o rollout.mp4
SESSION=$(curl -sf -F video=@prompt.mp4 "$URL/act/sessions" | "$PY" -c 'import json, sys; print(json.load(sys.stdin)["session_id"])')
"$PY" -c 'import json; from sim.env import FrankaKitchenEnv; obs, _ = FrankaKitchenEnv().reset(seed=0); print(json.dumps({"observation": obs.tolist()}))' > obs.json
curl -sf "$URL/act/sessions/$SESSION/step" -H 'content-type: application/json' -d @obs.json; echo   # the next 8 x 9 joint targets
curl -sf -X DELETE "$URL/act/sessions/$SESSION"; echo
curl -sf -F video=@prompt.mp4 -F segments=4 "$URL/imagine" -o imagine.json   # Imagine-Demo for the video
"$PY" -c 'import json; print("retrieved clips of", [s["task"] for s in json.load(open("imagine.json"))["segments"]])'
