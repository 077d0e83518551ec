"""The page at ``/`` and what it reads besides the API proper.

* ``GET /`` -- the page (``server/page/index.html``: no CDN, no build step), for a person
  next to the robot: what is loaded, ``/act`` with a prompt and its rollout side by side,
  ``/imagine`` with each segment's retrieved clip;
* ``GET /store/summary`` -- clips per demonstrator and task;
* ``GET /prompts`` and ``GET /prompts/{demonstrator}/{index}/video`` -- the served dataset's
  held-out eval prompts (with their tasks) and their videos, to try the service without a
  video of one's own (the dataset is the manifest's, or the one the encoder was trained on);
* ``GET /clips/{clip_id}/thumbnail.png`` -- a strip of a clip's frames (``thumbnails.py``).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import HTMLResponse, Response
from starlette.concurrency import run_in_threadpool

from server.schemas import PromptInfo, PromptList, StoreSummary, error_responses
from server.state import ServiceState, get_state
from server.thumbnails import png_bytes, strip

router = APIRouter(tags=["page"])
PAGE = Path(__file__).resolve().parents[1] / "page" / "index.html"
MAX_PROMPT_FRAMES = 2000  # a served prompt's video is re-encoded on request: bounded


@lru_cache(maxsize=1)
def _page() -> str:
    return PAGE.read_text()


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
def page() -> HTMLResponse:
    return HTMLResponse(_page())


@router.get("/store/summary", response_model=StoreSummary)
def store_summary(request: Request) -> StoreSummary:
    """How many clips the store holds, per demonstrator and task (a clip without one counts under "")."""
    store = get_state(request).store
    counts = store.counts()
    return StoreSummary(clips=len(store), dim=store.dim, demonstrators=counts)


def served_dataset(state: ServiceState) -> Path | None:
    """The dataset the served models came from: the manifest's, else the encoder run's."""
    from rhyme_data.dataset import CARD

    candidates = []
    if state.models.manifest is not None:
        from training.manifest import Manifest

        try:
            manifest = Manifest.load(state.models.manifest)
            candidates.append(manifest.resolve(manifest.data, "dataset") if manifest.data else None)
        except ValueError:
            pass
    if state.encoder is not None:
        candidates.append(state.encoder.runner.meta.get("data"))
    for candidate in candidates:
        if candidate and (Path(candidate) / CARD).is_file():
            return Path(candidate)
    return None


def _episodes(state: ServiceState) -> list:
    data = served_dataset(state)
    if data is None:
        return []
    from rhyme_data.dataset import KitchenDataset

    ds = KitchenDataset(data)
    out = []
    for demo in ds.card.get("eval_demonstrators", ds.demonstrators):
        out += [(demo, i, ep) for i, ep in enumerate(ds.episodes("eval", demo))]
    return out


@router.get("/prompts", response_model=PromptList)
def prompts(request: Request) -> PromptList:
    """The served dataset's eval prompts (held-out compositions), every demonstrator's and the
    robot's; empty when the service knows no dataset."""
    listed = [
        PromptInfo(
            demonstrator=demo,
            index=i,
            tasks=list(ep.tasks),
            frames=len(ep),
            video_url=str(request.url_for("prompt_video", demonstrator=demo, index=i)),
        )
        for demo, i, ep in _episodes(get_state(request))
    ]
    return PromptList(prompts=listed)


@router.get(
    "/prompts/{demonstrator}/{index}/video",
    response_class=Response,
    responses={200: {"content": {"video/mp4": {}}}, **error_responses(404, 422)},
)
async def prompt_video(demonstrator: str, index: int, request: Request) -> Response:
    """An eval prompt of the served dataset as MP4 (what ``rhyme data export-video`` writes)."""
    state = get_state(request)
    found = [ep for demo, i, ep in _episodes(state) if demo == demonstrator and i == index]
    if not found:
        raise HTTPException(
            status_code=404, detail=f"no eval prompt {index} of {demonstrator!r} in the served dataset"
        )
    frames = found[0].group["frames"][:MAX_PROMPT_FRAMES]
    return Response(await run_in_threadpool(_mp4, frames), media_type="video/mp4")


def _mp4(frames) -> bytes:
    import tempfile

    from rhyme_data.video import write_video

    with tempfile.TemporaryDirectory() as tmp:
        return write_video(Path(tmp) / "prompt.mp4", frames).read_bytes()


@router.get(
    "/clips/{clip_id}/thumbnail.png",
    response_class=Response,
    responses={
        200: {"content": {"image/png": {}}},
        204: {"description": "The clip exists but this server has no frames of it (stored as embeddings)"},
        **error_responses(404, 422),
    },
)
async def clip_thumbnail(clip_id: str, request: Request) -> Response:
    """A strip of the clip's frames: kept from its upload, or made from the served dataset's
    episode its ``meta.path`` names; 204 (no content) for a clip stored as bare embeddings,
    404 for an unknown clip."""
    state = get_state(request)
    record = state.store.get(clip_id, with_embeddings=False)  # 404 for an unknown id
    kept = state.thumbnails.get(clip_id)
    if kept is not None:
        return Response(kept, media_type="image/png")
    path = record.meta.get("path") if isinstance(record.meta, dict) else None
    data = served_dataset(state) if isinstance(path, str) else None
    image = None if data is None else await run_in_threadpool(_dataset_strip, data, path)
    if image is None:  # the clip is there, its frames are not: nothing to show
        return Response(status_code=204)
    state.thumbnails.save_png(clip_id, image)  # the next request reads it back
    return Response(image, media_type="image/png")


def _dataset_strip(data: Path, path: str) -> bytes | None:
    import zarr

    from rhyme_data.dataset import STORE

    root = zarr.open_group(str(data / STORE), mode="r")
    if path not in root:
        return None
    return png_bytes(strip(root[path]["frames"][:]))
