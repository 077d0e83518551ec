"""What a new user gets from ``bash scripts/serve.sh``: time to the first ``/healthz`` and what
the served model does with the quickstart's prompt.

Runs ``scripts/serve.sh`` of ``--repo`` (a fresh clone measures the whole first run: set-up,
building the demo models, starting the server), polls ``/healthz``, then exports the
quickstart's prompt video (sphere-easy eval prompt 0, exactly as the README does) and posts it
to ``/act`` once per seed, counting the prompted tasks each rollout completes::

    git clone -q . /tmp/fresh && python benchmarks/serve_demo.py --repo /tmp/fresh \\
        --seeds 0,1,2,3,4 --note "fresh clone, quiet 2-core machine" --out runs/bench/serve-demo.json

``measured`` in the JSON is the UTC date of the run, followed by ``--note`` (the conditions
it ran under, which the script cannot see: what else was running, the machine).

The server is stopped at the end; the models stay in ``REPO/artifacts/demo`` for the next run.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
from _serve import wait_for_health

from rhyme_data.dataset import KitchenDataset


def write_strip(prompt: bytes, rollout: bytes, path: Path, title: str, frames: int = 8) -> None:
    """Two rows of evenly spaced frames: the prompt video, then the robot's rollout."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from rhyme_data.video_decode import decode_video

    rows = [
        ("prompt (sphere-easy)", decode_video(prompt, 128)),
        ("robot rollout (/act)", decode_video(rollout, 128)),
    ]
    fig, axes = plt.subplots(2, frames, figsize=(1.6 * frames, 3.6))
    for r, (label, video) in enumerate(rows):
        for c, t in enumerate(np.linspace(0, len(video) - 1, frames).round().astype(int)):
            axes[r, c].imshow(video[t])
            axes[r, c].set_xticks([]), axes[r, c].set_yticks([])
            axes[r, c].set_xlabel(f"{100 * t / max(1, len(video) - 1):.0f} %", fontsize=7)
        axes[r, 0].set_ylabel(label, fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repo", type=Path, default=Path(__file__).resolve().parents[1])
    parser.add_argument("--port", type=int, default=8765)
    parser.add_argument("--seeds", default="0", help="comma-separated /act seeds")
    parser.add_argument("--timeout-min", type=float, default=60.0, help="give up on /healthz after this")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument(
        "--strip", type=Path, help="PNG: the prompt above the first seed's rollout, 8 frames each"
    )
    parser.add_argument("--note", default="", help="The conditions of the run, after its date in `measured`")
    args = parser.parse_args()
    repo = args.repo.resolve()
    url = f"http://127.0.0.1:{args.port}"
    env = {**os.environ, "PORT": str(args.port), "MUJOCO_GL": "egl"}
    had_models = (repo / "artifacts/demo/results.json").is_file()

    t0 = time.monotonic()
    started = dt.datetime.now(dt.UTC).date().isoformat()
    log = open(args.out.with_suffix(".log"), "w")  # noqa: SIM115 (the server writes to it until killed)
    proc = subprocess.Popen(
        ["bash", "scripts/serve.sh"],
        cwd=repo,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        health = wait_for_health(url, proc, 60 * args.timeout_min, poll_s=1.0)
        first_health_s = time.monotonic() - t0
        prompt = args.out.parent / "serve-demo-prompt.mp4"
        data = repo / json.loads((repo / "artifacts/demo/manifest.json").read_text())["data"]
        export = [str(repo / ".venv/bin/rhyme"), "data", "export-video", str(data), "--split", "eval"]
        export += ["--demonstrator", "sphere-easy", "--index", "0", "--out", str(prompt.resolve())]
        subprocess.run(export, cwd=repo, env=env, check=True, capture_output=True)
        prompted = next(KitchenDataset(data).episodes("eval", "sphere-easy")).tasks
        rollouts = []
        for i, seed in enumerate(int(s) for s in args.seeds.split(",")):
            film = args.strip is not None and i == 0
            form = {"seed": str(seed), **({"return_video": "true", "video_size": "128"} if film else {})}
            with open(prompt, "rb") as f:
                reply = httpx.post(f"{url}/act", files={"video": f}, data=form, timeout=600)
            reply.raise_for_status()
            done = reply.json()["completed_tasks"]
            if film:
                rollout = httpx.get(reply.json()["video_url"], timeout=60).content
                write_strip(
                    prompt.read_bytes(), rollout, args.strip, f"seed {seed}: completed {', '.join(done)}"
                )
            rollouts.append(
                {"seed": seed, "completed": done, "prompted_completed": sum(t in done for t in prompted)}
            )
            print(f"seed {seed}: completed {done}")
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)
        log.close()
    counts = [r["prompted_completed"] for r in rollouts]
    timings = repo / "artifacts/demo/timings.json"
    document = {
        "command": "python " + shlex.join(sys.argv),
        "models_built_now": not had_models,
        "first_healthz_s": round(first_health_s, 1),
        # rhyme reproduce's stages when this run built the models; the rest of first_healthz_s is
        # scripts/setup.sh and the server's start
        "build_stage_seconds": json.loads(timings.read_text())["stages"] if timings.is_file() else None,
        "health": health,
        "prompt_tasks": prompted,
        "rollouts": rollouts,
        "mean_prompted_completed": sum(counts) / len(counts),
        "seed0_prompted_completed": next((r["prompted_completed"] for r in rollouts if r["seed"] == 0), None),
        "measured": ", ".join(filter(None, (started, args.note))),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(document, indent=2) + "\n")
    print(
        json.dumps({k: document[k] for k in ("first_healthz_s", "prompt_tasks", "mean_prompted_completed")})
    )


if __name__ == "__main__":
    main()
