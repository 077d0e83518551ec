"""/act benchmark: a 10 s prompt video (125 frames at 12.5 Hz) against a real ``rhyme serve``.

Measures, through the SDK over loopback:

* ``POST /act``: the server's time to the first action chunk (upload received -> decode ->
  phi -> first policy step), the same after decoding (``first_chunk_after_decode``), the
  rollout's own parts (``policy``, ``physics``) and the whole rollout in the MuJoCo kitchen,
  plus the client's wall time (upload and JSON included);
* closed loop: ``POST /act/sessions`` (decode + phi once) then ``.../step`` latency p50/p99,
  the observations coming from a local sim that executes each returned chunk. Create +
  first step is the client-observed time to the first chunk of a session.

    python benchmarks/bench_act.py --encoder runs/enc-tiny --policy runs/pol-tiny --data data/tiny \\
        --out runs/bench_act.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import emit
from _serve import start_server

REPO = Path(__file__).resolve().parents[1]
PROMPT_FRAMES = 125  # 10 s at the 12.5 Hz control rate


def make_prompt(data: Path, demonstrator: str, scale: int, out: Path) -> Path:
    """The first 125 frames of the demonstrator's first eval prompt (looped if shorter), as MP4."""
    from rhyme_data.dataset import KitchenDataset
    from rhyme_data.video import write_video

    frames = next(KitchenDataset(data).episodes("eval", demonstrator))["frames"]
    reps = -(-PROMPT_FRAMES // len(frames))
    frames = np.concatenate([frames] * reps)[:PROMPT_FRAMES]
    return write_video(out, frames, scale=scale)


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def bench_act(client, prompt: Path, repeats: int, max_steps: int) -> dict:
    rows = []
    for i in range(repeats):
        t0 = time.perf_counter()
        result = client.act(prompt, seed=i, max_steps=max_steps)
        wall = (time.perf_counter() - t0) * 1e3
        t = result.timings_ms
        rows.append(
            {
                **t,
                "first_chunk_after_decode": t["first_chunk"] - t["decode"],
                "client_wall": wall,
                "steps": result.steps,
            }
        )
    keys = ["decode", "encode", "wait", "first_chunk", "first_chunk_after_decode", "policy", "physics"]
    keys += ["rollout", "total", "client_wall"]
    return {
        "repeats": repeats,
        "max_steps": max_steps,
        "median_ms": {k: statistics.median(r[k] for r in rows) for k in keys},
        "max_ms": {k: max(r[k] for r in rows) for k in keys},
        "rows": rows,
    }


def bench_session(client, prompt: Path, steps: int, sessions: int) -> dict:
    from sim.env import FrankaKitchenEnv

    latencies: list[float] = []
    policy_ms: list[float] = []
    first_chunk: list[float] = []
    env = FrankaKitchenEnv()
    for k in range(sessions):
        obs, _ = env.reset(seed=k)
        t0 = time.perf_counter()
        info = client.create_session(prompt)
        for i in range(steps):
            t1 = time.perf_counter()
            step = client.step(info.session_id, obs)
            now = time.perf_counter()
            if i == 0:
                first_chunk.append((now - t0) * 1e3)
            latencies.append((now - t1) * 1e3)
            policy_ms.append(step.timings_ms["policy"])
            for action in step.actions:
                obs, *_ = env.step(action.astype(np.float64))
        client.delete_session(info.session_id)
    env.close()
    return {
        "sessions": sessions,
        "steps_per_session": steps,
        "create_plus_first_step_ms_median": statistics.median(first_chunk),
        "step_ms": {"p50": pct(latencies, 50), "p99": pct(latencies, 99), "mean": float(np.mean(latencies))},
        "server_policy_ms": {"p50": pct(policy_ms, 50), "p99": pct(policy_ms, 99)},
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--encoder", type=Path)
    p.add_argument("--policy", type=Path)
    p.add_argument("--manifest", type=Path)
    p.add_argument("--demonstrator", default="sphere-easy")
    p.add_argument("--mode", default=None)
    p.add_argument("--data", type=Path, required=True, help="Dataset with eval prompts (the prompt video).")
    p.add_argument("--prompt-scale", type=int, default=1, help="Upscale the 64 px prompt (decode cost).")
    p.add_argument("--repeats", type=int, default=5, help="/act requests (after one warm-up).")
    p.add_argument("--max-steps", type=int, default=280, help="Rollout length of each /act.")
    p.add_argument("--session-steps", type=int, default=100)
    p.add_argument("--sessions", type=int, default=3)
    p.add_argument("--torch-threads", type=int, default=1)
    p.add_argument("--inference-steps", type=int, help="Override the policy's denoising step count.")
    p.add_argument("--port", type=int, default=8766)
    p.add_argument("--out", type=Path)
    args = p.parse_args()

    from client import RhymeClient

    tmp = Path(tempfile.mkdtemp(prefix="bench-act-"))
    prompt = make_prompt(args.data, args.demonstrator, args.prompt_scale, tmp / "prompt.mp4")
    serve = ["--store", str(tmp / "store")]
    if args.manifest:
        serve += ["--manifest", str(args.manifest), "--demonstrator", args.demonstrator]
        serve += ["--mode", args.mode] if args.mode else []
    else:
        serve += ["--encoder", str(args.encoder), "--policy", str(args.policy)]
    serve += ["--inference-steps", str(args.inference_steps)] if args.inference_steps else []
    proc = start_server(
        serve, args.port, {**os.environ, "MUJOCO_GL": "egl", "RHYME_TORCH_THREADS": str(args.torch_threads)}
    )
    try:
        with RhymeClient(f"http://127.0.0.1:{args.port}", timeout=600) as c:
            health = c.health()
            t0 = time.perf_counter()
            cold = c.act(prompt, max_steps=8)
            cold_ms = {**cold.timings_ms, "client_wall": (time.perf_counter() - t0) * 1e3}
            act = bench_act(c, prompt, args.repeats, args.max_steps)
            session = bench_session(c, prompt, args.session_steps, args.sessions)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    report = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "cpus": os.cpu_count(),
        "loadavg_at_end": os.getloadavg(),
        "torch_threads": args.torch_threads,
        "inference_steps": args.inference_steps,
        "prompt": {"frames": PROMPT_FRAMES, "pixels": 64 * args.prompt_scale, "bytes": prompt.stat().st_size},
        "encoder": health.encoder,
        "policy": health.policy,
        "cold_first_request_ms": cold_ms,
        "act": act,
        "session": session,
    }
    emit(report, args.out)
    m = act["median_ms"]
    print(
        f"\n/act {PROMPT_FRAMES}-frame prompt, {args.max_steps} steps (median of {args.repeats}): "
        f"first chunk {m['first_chunk']:.0f} ms (decode {m['decode']:.0f}, encode {m['encode']:.0f}; "
        f"{m['first_chunk_after_decode']:.0f} after decoding), "
        f"rollout {m['rollout']:.0f} ms, client wall {m['client_wall']:.0f} ms; "
        f"session step p50 {session['step_ms']['p50']:.1f} ms, p99 {session['step_ms']['p99']:.1f} ms",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
