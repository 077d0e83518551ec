"""The page at ``/`` in a real browser (headless Chromium, Debian's, driven by Playwright)
against a real ``rhyme serve`` of the tiny models: it loads without a console error, an
uploaded prompt comes back as a rollout video, and what the page shows is what the API
answers to the same request."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import httpx
import pytest

pytestmark = pytest.mark.slow  # a real server process and a browser

pytest_plugins = ["act_fixtures"]

STEPS = 24  # three action chunks of the tiny policy
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is a dev dependency")
    if CHROMIUM is None:
        pytest.skip("no chromium here (scripts/setup.sh installs Debian's package)")
    with sync_api.sync_playwright() as p:
        # --no-sandbox: CI runs as root, where Chromium's sandbox cannot start
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield browser
        browser.close()


@pytest.fixture(scope="module")
def served(serve, tiny_manifest: Path, tiny_dataset: Path, tmp_path_factory):
    """The tiny models from a manifest, with three play clips uploaded as videos (so the page
    has a store to show and clips with frames to retrieve)."""
    from act_fixtures import MODE

    from rhyme_data.dataset import KitchenDataset
    from rhyme_data.video import write_video

    server = serve(["--manifest", str(tiny_manifest), "--demonstrator", "sphere-easy", "--mode", MODE])
    folder = tmp_path_factory.mktemp("clips")
    for ep in list(KitchenDataset(tiny_dataset).episodes("play", "sphere-easy"))[:3]:
        video = write_video(folder / f"{ep.path.rsplit('/', 1)[-1]}.mp4", ep["frames"])
        with video.open("rb") as fh:
            r = httpx.post(
                server.url + "/clips",
                files={"video": (video.name, fh)},
                data={"task": "+".join(ep.tasks), "demonstrator": "sphere-easy"},
                timeout=60,
            )
        assert r.status_code == 201, r.text
    return server


def _open(browser, url: str):
    page = browser.new_page(viewport={"width": 1500, "height": 1000})
    problems: list[str] = []
    page.on(
        "console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None
    )
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.goto(url)
    page.wait_for_selector("#models >> text=policy:")
    page.wait_for_selector("#store-table")
    return page, problems


def test_the_page_shows_what_is_loaded_and_acts_on_an_uploaded_prompt(
    browser, served, prompt_video, tmp_path
):
    page, problems = _open(browser, served.url + "/")
    health = httpx.get(served.url + "/healthz").json()
    assert health["policy"]["mode"] in page.inner_text("#models")
    store = httpx.get(served.url + "/store/summary").json()
    assert page.locator("#store-table tr").count() == 1 + len(store["demonstrators"])
    page.set_input_files("#act-file", str(prompt_video.mp4))
    page.fill("#act-seed", "3")
    page.fill("#act-steps", str(STEPS))
    page.click("#act-run")
    page.wait_for_selector("#completed-tasks", timeout=120_000)
    page.wait_for_function(
        "document.getElementById('act-rollout-video').src.startsWith('blob:')", timeout=60_000
    )
    shown = [t.inner_text() for t in page.locator("#completed-tasks .task").all()]
    with prompt_video.mp4.open("rb") as fh:
        api = httpx.post(
            served.url + "/act",
            files={"video": ("prompt.mp4", fh)},
            data={"seed": "3", "max_steps": str(STEPS)},
            timeout=120,
        ).json()
    assert shown == api["completed_tasks"]
    assert f"{api['steps']} steps" in page.inner_text("#act-phase")
    duration = page.evaluate("document.getElementById('act-rollout-video').duration")
    assert duration > 0  # the rollout plays in the page
    shot = Path(os.environ.get("RHYME_PAGE_SCREENSHOT", tmp_path / "page.png"))
    page.screenshot(path=str(shot), full_page=True)
    assert shot.stat().st_size > 20_000
    assert problems == []


def test_a_served_prompt_and_imagine_with_its_clips(browser, served):
    page, problems = _open(browser, served.url + "/")
    prompts = httpx.get(served.url + "/prompts").json()["prompts"]
    robot = next(p for p in prompts if p["demonstrator"] == "robot")
    page.select_option("#imagine-prompt", f"robot/{robot['index']}")
    page.fill("#imagine-segments", "2")
    page.click("#imagine-run")
    page.wait_for_selector(".segment", timeout=60_000)
    video = httpx.get(robot["video_url"]).content
    api = httpx.post(
        served.url + "/imagine", files={"video": ("robot.mp4", video)}, data={"segments": "2"}, timeout=60
    ).json()
    rows = page.locator(".segment").all()
    assert len(rows) == len(api["segments"]) == 2
    for row, segment in zip(rows, api["segments"], strict=True):
        assert segment["clip_id"] in row.inner_text()
        # the clip arrived as a video: its frames are shown
        page.wait_for_function(
            "(img) => img && img.complete && img.naturalWidth > 0", arg=row.locator("img").element_handle()
        )
    assert problems == []


def test_errors_of_the_api_are_shown_in_the_page(browser, served, prompt_video):
    page, problems = _open(browser, served.url + "/")
    page.click("#act-run")  # nothing chosen
    page.wait_for_selector("#act-error >> text=choose a video file")
    page.set_input_files("#act-file", str(prompt_video.mp4))
    page.fill("#act-steps", "100000000")  # over the server's limit: its 422, in words
    page.click("#act-run")
    page.wait_for_selector("#act-error >> text=HTTP 422")
    assert "max_steps" in page.inner_text("#act-error")
    page.keyboard.press("Tab")  # the controls are reachable from the keyboard
    assert page.evaluate("document.activeElement !== document.body")
    assert [p for p in problems if "422" not in p] == []  # the browser logs the refused request itself
