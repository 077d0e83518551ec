"""Service settings: one frozen pydantic-settings model, filled from arguments and ``RHYME_*``
environment variables (``RHYME_API_TOKEN``, ``RHYME_MAX_BODY_BYTES``...; empty ones count as unset).

``create_app(settings)`` is the single entry point: the models to load (an encoder run,
a policy run, or a ``manifest.json`` from ``rhyme reproduce`` plus a demonstrator and a
mode) and every limit live here. A value of the wrong type is a ``pydantic.ValidationError``
that names the variable's field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from sim.constants import CONTROL_HZ, EVAL_STEPS
from training.modes import DEFAULT_MODE, MODES  # noqa: F401  (re-exported)

MB = 1024 * 1024


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="RHYME_", env_ignore_empty=True, frozen=True, extra="forbid")

    store_dir: Path = Path("stores/default")
    dim: int | None = None  # fixed at store creation; None = set by the first clip
    frames_per_clip: int = 30  # resampled length clips are scored at (a store property)
    # How the index holds the resampled clips: float32 or float16 (half the memory; searches
    # stay exact for the stored rows), in RAM or in a file under STORE/index (read with pread).
    index_storage: Literal["float32", "float16"] = "float32"
    index_on_disk: bool = False
    # "ray": the clips are spread over index_shards Ray actors (retrieval.sharded); "local" with
    # index_shards > 1 shards them inside this process. SQLite stays the one durable copy.
    index_backend: Literal["local", "ray"] = "local"
    index_shards: int = Field(default=1, ge=1, le=1024)
    max_body_bytes: int = 64 * MB  # larger request bodies get 413
    header_timeout_s: float = 10.0  # a request's headers must be complete this soon (else 408, closed)
    body_timeout_s: float = 60.0  # a body must arrive this soon after it is first read (else 408)
    max_batch_clips: int = 10_000  # clips per POST /clips/batch
    api_token: str | None = Field(default=None, repr=False)  # writes need "Authorization: Bearer <token>"
    reg: float = 0.05  # default Sinkhorn regularisation (a request may override it)
    tol: float = 1e-6  # Sinkhorn marginal tolerance
    approx_candidates: int = 64  # candidates per segment when exact=false
    audit_rate: float = 0.0  # share of approximate queries re-run exactly to measure recall
    # --- models (explicit runs win over the manifest's entries) --------------------------
    encoder_run: Path | None = None  # phi run directory: enables video uploads
    policy_run: Path | None = None  # policy run directory: enables /act
    manifest: Path | None = None  # manifest.json written by `rhyme reproduce`
    demonstrator: str | None = None  # which manifest entries to load
    mode: str = DEFAULT_MODE  # which of the demonstrator's policies to load
    # torch intra-op threads for phi and the policy. One: requests run side by side instead,
    # and on a busy 2-core box two spinning OpenMP threads made a 16 ms policy step take 2 s.
    torch_threads: int = 1  # 0 keeps torch's default
    policy_inference_steps: int | None = None  # denoising calls per action chunk; None: the policy's own
    # --- video uploads ---------------------------------------------------------------------
    max_video_bytes: int = 32 * MB  # uploaded video file size
    max_video_frames: int = 1500  # frames after resampling (2 min at 12.5 Hz)
    max_video_side: int = 4096  # width or height of a decoded frame
    max_decoded_bytes: int = 512 * MB  # raw frames an .npz/.npy may expand to
    max_decoded_frames: int = 6000  # frames a container may hold before resampling
    max_decoded_pixels: int = 1 << 30  # width x height summed over those frames (~500 full-HD)
    max_decode_cpu_s: float = 5.0  # CPU seconds one upload may spend decoding
    video_fps: float = CONTROL_HZ  # uploads are resampled to the control rate; 0 keeps every frame
    max_decodes: int = 2  # uploads decoded and embedded at once
    max_queued_decodes: int = 4  # uploads waiting beyond those get 503 + Retry-After
    # --- JSON bodies and searches ----------------------------------------------------------
    max_json_values: int = 8_000_000  # numbers in one JSON body, counted before it is parsed
    max_query_frames: int = 10_000  # frames of an /imagine query
    max_query_points: int = 8192  # segments x frames_per_segment of one /imagine query
    # OT: cost-matrix entries solved per query (pairs x frames x clip frames), ~4-5 CPU-s here.
    # A query near some clips needs far less; one far from all of them defeats the pruning.
    max_ot_work: int = 40_000_000
    max_tcc_work: int = 20_000_000  # TCC: points x max(frames, clip frames) x clips scored (~3 s here)
    max_searches: int = 2  # /imagine searches at once
    max_queued_searches: int = 8  # searches waiting beyond those get 503 + Retry-After
    # --- /act ------------------------------------------------------------------------------
    max_act_steps: int = 600  # upper bound on max_steps of one rollout (4-task episodes need <= 400)
    default_act_steps: int = EVAL_STEPS  # the policy evaluation horizon
    act_render_size: int = 128  # rollout video size (pixels) when return_video is asked for
    max_act_video_frames: int = 100  # longer rollouts render every n-th step (a frame costs ~8 steps)
    act_video_ttl_s: float = 600.0  # rollout videos are deleted this long after they are made
    max_act_videos: int = 32  # oldest rollout videos are deleted beyond this count
    max_rollouts: int = 1  # concurrent /act rollouts (each one is CPU-bound)
    max_queued_rollouts: int = 4  # /act requests waiting beyond those get 503 + Retry-After
    session_ttl_s: float = 300.0  # an idle closed-loop session expires after this
    max_sessions: int = 32  # open sessions at once; more get 429
    max_sessions_per_client: int = 8  # open sessions per client address; more get 429

    @classmethod
    def from_env(cls, **overrides: object) -> Settings:
        """Defaults, then ``RHYME_<FIELD>`` variables, then the overrides that are not None."""
        return cls(**{k: v for k, v in overrides.items() if v is not None})

    def replace(self, **changes: object) -> Settings:
        """A copy with ``changes`` applied (values of the fields' types; they are not re-parsed)."""
        return self.model_copy(update=changes)

    def was_given(self, name: str) -> bool:
        """Whether ``name`` came from the environment or an argument rather than its default."""
        return name in self.model_fields_set
