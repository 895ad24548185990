"""The studio web page in a real headless Chromium (Debian's ``chromium``), driven by Playwright.

Submits a bundled example through the page, sees the progress bar move and the energy chart draw, the
result rendered in the 3D viewer (pixels, not just a canvas element), downloads a GLB the Khronos
validator accepts; and submits a bad file to see the API's reason next to its field. A finished job
opened by link in fresh pages (and from the list) draws all three meshes with one viewer; cancelling a
running and a queued job updates the text; dropping a contact group and re-solving gives a second job
that does not hold it. A sequence onto a skinned target plays its skeletal result.glb itself (AnimationMixer),
each frame's skinned vertices those of its ``?rig=vertex`` frames, reviewed frame by frame (steps, loop, speed, the
clip's time, the frame's figures). The quality report downloads as JSON; Delete asks first and can be undone for
5 s; an animation's progress counts the clip's own frames and gives its finishing steps a percentage. Every request the page makes must stay on the
loopback server (no CDN), and but for the bad-file test none may answer 4xx/5xx (a normal session logs no
console error).

STUDIO_SCREENSHOTS=docs/screenshots makes the tests save the page during and after the job and the
contact list (the PNGs docs/web.md shows).
"""
import io
import json
import os
import re
import time
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest

from service_helpers import gltf_report, require_node, wait_for

CHROMIUM = Path(os.environ.get("STUDIO_CHROMIUM", "/usr/bin/chromium"))
# Software WebGL (SwiftShader) so three.js renders without a GPU; nothing phones home.
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-dev-shm-usage"]
EXAMPLE = "hands_on_hips_thin_to_big"  # it has contacts: the highlight toggle has green to show
ITERATIONS = 30


def unavailable(reason: str) -> None:
    """Skip the module where a tool is missing locally; fail it under CI (.ci/run sets CI=1), which installs
    every tool, so that there a missing one cannot pass as a skip."""
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI is set)", pytrace=False)
    pytest.skip(reason, allow_module_level=True)


try:
    from playwright import sync_api
except ImportError:
    unavailable("no playwright: pip install -e '.[dev]'")
if not CHROMIUM.exists():
    unavailable(f"no Chromium at {CHROMIUM}: apt-get install chromium (.ci/run does)")
# the page imports three.js from node_modules (served at /vendor/three): without it every test would wait out its
# 30 s time-out on a viewer that never loads, so one failure here, whether CI is set or not (`make test` runs npm ci)
require_node("three", "gltf-validator")


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
        yield b
        b.close()


@contextmanager
def studio(browser, api_url, path="/", strict=True):
    """A fresh browser context with a page at the studio (``path``: e.g. ``/#job=<id>``); fails if the page
    requests anything but the API server or logs an error, and (``strict``) if any answer is a 4xx/5xx."""
    context = browser.new_context(viewport={"width": 1440, "height": 1000}, accept_downloads=True)
    page = context.new_page()
    foreign, errors, failed = [], [], []
    host = urlparse(api_url).netloc
    page.on("response", lambda r: failed.append(f"{r.status} {r.request.method} {r.url}") if r.status >= 400 else None)

    def guard(route):
        url = urlparse(route.request.url)
        if url.scheme in ("http", "https") and url.netloc != host:
            foreign.append(route.request.url)
            return route.abort()
        return route.continue_()

    page.route("**/*", guard)
    page.on("pageerror", lambda exc: errors.append(f"{exc}\n{exc.stack}"))  # with where it was thrown
    # the browser logs every 4xx answer; those the page expects (422 of a bad file, 409 before the first
    # energies) are the API speaking, not page errors
    expected = "Failed to load resource: the server responded with a status of 4"
    page.on("console", lambda m: errors.append(m.text)
            if m.type == "error" and (strict or not m.text.startswith(expected)) else None)
    page.goto(api_url + path)
    yield page
    context.close()
    assert not foreign, f"the page fetched outside the service: {foreign}"
    assert not errors, f"page errors: {errors} (answers 4xx/5xx: {failed})"
    assert not (strict and failed), f"answers 4xx/5xx in a normal session: {failed}"


@pytest.fixture
def page(browser, api_url):
    """A page at the studio; no foreign request, no console error, no 4xx/5xx answer."""
    with studio(browser, api_url) as p:
        yield p


@pytest.fixture
def lenient_page(browser, api_url):
    """As ``page``, but the API may refuse (the 422 of a bad file is the point of the test)."""
    with studio(browser, api_url, strict=False) as p:
        yield p


def screenshot(page, name: str) -> None:
    """Save the whole page as a small PNG (256 colours) when STUDIO_SCREENSHOTS names a folder."""
    folder = os.environ.get("STUDIO_SCREENSHOTS")
    if folder:
        from PIL import Image
        Path(folder).mkdir(parents=True, exist_ok=True)
        image = Image.open(io.BytesIO(page.screenshot(full_page=True))).convert("RGB")
        # octree keeps the few saturated colours (curves, highlights) that a median cut merges into grey
        image.quantize(256, method=Image.Quantize.FASTOCTREE).save(Path(folder) / name, optimize=True)


def pixels(locator) -> np.ndarray:
    """The element as rendered (RGB array), from a real screenshot."""
    from PIL import Image
    return np.asarray(Image.open(io.BytesIO(locator.screenshot())).convert("RGB")).astype(float)



def test_submit_example_watch_compare_download(page, one_worker, tmp_path):
    started = time.monotonic()
    page.wait_for_selector(f"#example option[value='{EXAMPLE}']", state="attached")
    page.select_option("#example", EXAMPLE)
    # before any job: the example's preview picture, loaded
    page.wait_for_function("document.getElementById('preview-img').complete && "
                           "document.getElementById('preview-img').naturalWidth > 0")
    assert page.is_visible("#preview") and page.get_attribute("#preview-img", "src").endswith(f"/{EXAMPLE}/preview.png")
    # The paper preset: 30 of its iterations keep the contacts (green) and leave penetrations (red) for the
    # highlights to show; the default preset resolves every penetration.
    page.select_option("#preset", "paper")
    page.fill("#max_iterations", str(ITERATIONS))
    page.fill("#snapshot_every", "10")
    page.click("#submit-button")
    page.wait_for_function("location.hash.startsWith('#job=')")
    job_id = page.evaluate("location.hash.slice(5)")

    # progress moves: several distinct values strictly between 0 and 1 while it runs
    seen = set()

    def moved():
        value = page.eval_on_selector("#progress", "p => p.value")
        if 0 < value < 1:
            seen.add(round(value, 3))
        return len(seen) >= 3 or value == 1
    wait_for(moved, 60, interval=0.05, what="the progress bar to move")
    assert len(seen) >= 2, f"progress values seen while running: {sorted(seen)}"
    assert "Iteration" in page.inner_text("#progress-text") or page.eval_on_selector("#progress", "p => p.value") == 1

    # the energy chart draws while the job runs
    page.wait_for_function("Number(document.getElementById('energy-chart').dataset.points) >= 2", timeout=30000)
    running_points = int(page.get_attribute("#energy-chart", "data-points"))
    if os.environ.get("STUDIO_SCREENSHOTS"):  # mid-run makes the better picture
        page.wait_for_function("document.getElementById('progress').value >= 0.5", timeout=30000)
        screenshot(page, "studio-running.png")

    # finished: the viewer shows the result next to the inputs
    page.wait_for_selector("#job-status.finished", timeout=60000)
    page.wait_for_function("document.getElementById('viewer').dataset.loaded === 'result'", timeout=30000)
    assert page.inner_text("#progress-text").startswith("Finished")
    points = int(page.get_attribute("#energy-chart", "data-points"))
    assert points >= running_points and points >= 2
    chart = pixels(page.locator("#energy-chart"))
    assert (chart.min(axis=2) < 200).mean() > 0.01, "the energy chart is blank"

    view = pixels(page.locator("#viewer-canvas"))
    thirds = np.array_split(view, 3, axis=1)
    for name, third in zip(("source pose", "target", "result"), thirds):
        assert third.std() > 8, f"the {name} view is blank (pixel std {third.std():.1f})"

    # highlight toggle: green (kept contacts) appears in the result view, by keyboard
    page.focus("#highlight-toggle")
    page.keyboard.press("Space")
    assert page.is_checked("#highlight-toggle")
    result = np.array_split(pixels(page.locator("#viewer-canvas")), 3, axis=1)[2]
    r, g, b = result[..., 0], result[..., 1], result[..., 2]
    assert ((g > r + 40) & (g > b + 40)).sum() > 20, "no green (kept contact) pixels in the result view"
    assert ((r > g + 60) & (r > b + 60)).sum() > 20, "no red (penetrating) pixels in the result view"

    # snapshots: the slider lists 0, 10, 20, 30 and scrubbing relabels the result view
    page.wait_for_selector("#snapshot-row:not([hidden])")
    assert page.get_attribute("#snapshot-slider", "max") == "3"
    page.focus("#snapshot-slider")
    page.keyboard.press("Home")
    page.wait_for_function("document.getElementById('result-label').textContent === 'Iteration 0'")
    assert page.get_attribute("#snapshot-slider", "aria-valuetext") == f"Iteration 0 of {ITERATIONS}"
    # the highlights are the final result's: none on an iteration, and a note says so
    assert page.is_visible("#snapshot-note")
    snapshot = np.array_split(pixels(page.locator("#viewer-canvas")), 3, axis=1)[2]
    r, g, b = snapshot[..., 0], snapshot[..., 1], snapshot[..., 2]
    assert ((r > g + 60) & (r > b + 60)).sum() == 0, "red (penetration) pixels on an iteration snapshot"
    page.keyboard.press("End")
    page.wait_for_function("document.getElementById('result-label').textContent === 'Result'")
    assert page.is_hidden("#snapshot-note")
    page.evaluate("document.activeElement.blur()")  # no focus ring in the picture
    screenshot(page, "studio-finished.png")

    # download the GLB through its link; it validates
    with page.expect_download() as download:
        page.click("#dl-glb")
    path = tmp_path / "result.glb"
    download.value.save_as(path)
    assert download.value.suggested_filename == f"{EXAMPLE}-{job_id}.glb"  # the API's name
    report = gltf_report(path)
    assert report["issues"]["numErrors"] == 0, report["issues"]
    csv_href = page.get_attribute("#dl-csv", "href")
    assert csv_href == f"/v1/jobs/{job_id}/energy?format=csv"
    assert page.get_attribute("#dl-csv", "download") == f"{EXAMPLE}-{job_id}-energy.csv"
    # the quality report downloads as JSON, named after the job, the status's quality in it
    with page.expect_download() as download:
        page.click("#dl-report")
    assert download.value.suggested_filename == f"{EXAMPLE}-{job_id}-report.json"
    report = json.loads(Path(download.value.path()).read_text())
    status = page.evaluate("studio.job")
    assert report["quality"] == status["quality"] and report["iterations"] == status["iterations"] == ITERATIONS
    # the job list names it, with its preset and status
    row = page.locator(f"#job-rows tr[data-job='{job_id}']")
    assert [c.strip() for c in row.locator("td").all_inner_texts()[:3]] == [EXAMPLE, "paper", "finished"]
    assert time.monotonic() - started < 75


def test_bad_file_shows_its_error_next_to_the_field(lenient_page, case_files, tmp_path):
    page = lenient_page
    bad = tmp_path / "pose.obj"
    bad.write_text(case_files["source_pose"].read_text() + "v 0 0 0\n")  # one vertex too many
    page.check("#source-files")
    page.set_input_files("#source_rest", str(case_files["source_rest"]))
    page.set_input_files("#source_pose", str(bad))
    page.set_input_files("#target_rest", str(case_files["target_rest"]))
    page.set_input_files("#segmentation", str(case_files["segmentation"]))
    page.click("#submit-button")
    error = page.locator("#err-source_pose")
    error.wait_for(state="visible", timeout=20000)
    text = error.inner_text()
    assert text.startswith("pose.obj: ") and "vertices" in text, text
    assert page.get_attribute("#source_pose", "aria-invalid") == "true"
    assert page.inner_text("#err-form") == "" and page.inner_text("#err-source_rest") == ""
    assert not page.evaluate("location.hash.startsWith('#job=')")

    # an option the solver refuses lands next to its input too
    page.check("#source-example")
    page.fill("#contact_threshold_ratio", "0.5")
    page.click("#submit-button")
    page.locator("#err-contact_threshold_ratio").wait_for(state="visible", timeout=20000)
    assert "0.1" in page.inner_text("#err-contact_threshold_ratio")

    # laptop and large monitor widths: nothing scrolls sideways
    for width, height in ((1280, 800), (2560, 1440)):
        page.set_viewport_size({"width": width, "height": height})
        assert page.evaluate("document.documentElement.scrollWidth <= window.innerWidth"), width


BELLY = "hand_on_belly"  # contact groups belly~forearm_l:0, belly~hand_l:0, foot_l~ground:0, foot_r~ground:0
_finished: dict[str, str] = {}


def finished_job(client, example: str, **options) -> str:
    """Id of a finished job of ``example`` submitted through the API (one per module and example)."""
    if example not in _finished:
        r = client.post("/v1/jobs", data={"example": example, "options": json.dumps(options)})
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
        wait_for(lambda: client.get(f"/v1/jobs/{job_id}").json()["status"] in ("finished", "failed"), 60,
                 what=f"{example} to finish")
        assert client.get(f"/v1/jobs/{job_id}").json()["status"] == "finished"
        _finished[example] = job_id
    return _finished[example]


def assert_three_meshes(page, job_id):
    """The viewer, built once, has all three meshes of the job in its scenes, and each third of the canvas
    is drawn."""
    page.wait_for_function(f"document.getElementById('viewer').dataset.loaded === 'result' && "
                           f"document.getElementById('viewer').dataset.job === '{job_id}'", timeout=30000)
    assert page.evaluate("studio.viewerClass.constructions") == 1
    summary = page.evaluate("studio.viewer.summary()")
    assert all(summary[v]["vertices"] > 1000 for v in ("source_pose", "target_rest", "result")), summary
    for name, third in zip(("source pose", "target", "result"),
                           np.array_split(pixels(page.locator("#viewer-canvas")), 3, axis=1)):
        assert third.std() > 8, f"the {name} view is blank (pixel std {third.std():.1f})"
    assert page.inner_text("#viewer-message") == ""


def test_finished_job_by_link_draws_all_three_meshes(browser, api_url, client, one_worker):
    job_id = finished_job(client, BELLY)
    for _ in range(3):  # the race it guards against lost a mesh one load in three
        with studio(browser, api_url, f"/#job={job_id}") as page:
            assert_three_meshes(page, job_id)
            assert page.inner_text("#progress-text").startswith("Finished")
    # first action after load: the job from the list
    with studio(browser, api_url) as page:
        page.click(f"#job-rows a[href='#job={job_id}']")
        assert_three_meshes(page, job_id)
        page.context.grant_permissions(["clipboard-read", "clipboard-write"])
        page.click("#copy-link")
        page.wait_for_function("document.getElementById('copy-status').textContent !== ''")
        assert page.evaluate("navigator.clipboard.readText()") == f"{api_url}/#job={job_id}"


# the largest |x| or |y| of the meshes' vertices projected by the viewer's camera (normalised device coordinates:
# within 1 is inside the view)
PROJECTED = """() => {
  const v = studio.viewer, p = v.camera.position.clone();
  v.camera.updateMatrixWorld();
  let most = 0;
  for (const mesh of Object.values(v.meshes)) {
    const a = mesh.geometry.attributes.position;
    for (let i = 0; i < a.count; i += 5) {
      p.fromBufferAttribute(a, i).applyMatrix4(mesh.matrixWorld).project(v.camera);
      most = Math.max(most, Math.abs(p.x), Math.abs(p.y));
    }
  }
  return most;
}"""
CAMERA = "studio.viewer.camera.position.toArray()"


def test_viewer_tools_and_layout(browser, api_url, client, one_worker):
    job_id = finished_job(client, BELLY)
    with studio(browser, api_url, f"/#job={job_id}") as page:
        page.set_viewport_size({"width": 1280, "height": 720})
        assert_three_meshes(page, job_id)
        # the first Tab reaches a skip link past the form and the job list; it keeps the job open
        page.keyboard.press("Tab")
        assert page.evaluate("document.activeElement.id") == "skip-link" and page.is_visible("#skip-link")
        page.keyboard.press("Enter")
        assert page.evaluate("document.activeElement.id") == "job-view" and page.evaluate("location.hash") == f"#job={job_id}"
        page.evaluate("window.scrollTo(0, 0)")
        # at 1280x720 the views are on screen without scrolling, every vertex inside its view
        box = page.eval_on_selector("#viewer-canvas", "c => c.getBoundingClientRect().toJSON()")
        assert page.evaluate("window.scrollY") == 0 and 0 < box["top"] and box["bottom"] <= 720, box
        assert 0.5 < page.evaluate(PROJECTED) <= 1.0
        # the ground grid at the solver's ground, in every view
        assert all(v["grid"] for v in page.evaluate("studio.viewer.summary()").values())
        assert page.evaluate("studio.viewer.grids.result.position.y") == client.get(f"/v1/jobs/{job_id}").json()["ground"]

        # orbit by dragging, then f, Home and a double-click frame all again
        framed = page.evaluate(CAMERA)
        for key in ("f", "Home", None):
            page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
            page.mouse.down()
            page.mouse.move(box["x"] + box["width"] / 2 + 120, box["y"] + box["height"] / 2 + 40, steps=5)
            page.mouse.up()
            assert not np.allclose(page.evaluate(CAMERA), framed, atol=1e-3)
            if key:
                page.keyboard.press(key)
            else:
                page.mouse.dblclick(box["x"] + 20, box["y"] + 20)
            assert np.allclose(page.evaluate(CAMERA), framed, atol=1e-6), key

        page.check("#wire-toggle")
        assert all(v["wireframe"] for v in page.evaluate("studio.viewer.summary()").values() if v["vertices"])
        page.uncheck("#wire-toggle")
        # solo/hide: without the target view the other two share the width, both drawn
        page.uncheck("#show-target_rest")
        summary = page.evaluate("studio.viewer.summary()")
        assert not summary["target_rest"]["shown"] and summary["result"]["shown"], summary
        assert page.is_hidden("#target-label")
        for name, half in zip(("source", "result"), np.array_split(pixels(page.locator("#viewer-canvas")), 2, axis=1)):
            assert half.std() > 8, f"the {name} view is blank with the target hidden"
        assert page.evaluate(PROJECTED) <= 1.0
        # overlay: the source pose (blue), then the case's naive transfer (orange), see-through over the result
        plain = np.array_split(pixels(page.locator("#viewer-canvas")), 2, axis=1)[1]
        page.select_option("#overlay", "source_pose")
        assert page.evaluate("studio.viewer.summary()")["result"]["ghost"] == "source_pose"
        over = np.array_split(pixels(page.locator("#viewer-canvas")), 2, axis=1)[1]
        bluer = (over[..., 2] - over[..., 0]) - (plain[..., 2] - plain[..., 0])
        assert (bluer > 20).sum() > 200, "no blue overlay in the result view"
        page.select_option("#overlay", "naive")
        page.wait_for_function("studio.viewer.summary().result.ghost === 'naive'")
        naive = np.array_split(pixels(page.locator("#viewer-canvas")), 2, axis=1)[1]
        redder = (naive[..., 0] - naive[..., 2]) - (plain[..., 0] - plain[..., 2])
        assert (redder > 20).sum() > 200, "no orange (naive transfer) overlay in the result view"
        page.check("#show-target_rest")
        screenshot(page, "studio-tools.png")


def test_cancel_updates_the_text(page, client, one_worker):
    slow = json.dumps({"max_iterations": 400, "min_iterations": 400})
    running = client.post("/v1/jobs", data={"example": EXAMPLE, "options": slow}).json()["id"]
    waiting = client.post("/v1/jobs", data={"example": EXAMPLE, "options": slow}).json()["id"]
    wait_for(lambda: client.get(f"/v1/jobs/{running}").json()["status"] == "running", 30, what="the first job to run")

    # the queued one: next in the queue (nothing queued ahead, a worker busy), then cancelled before it started
    page.evaluate(f"location.hash = 'job={waiting}'")
    page.wait_for_function("document.getElementById('job-detail').textContent.includes('next in the queue')")
    assert page.inner_text("#progress-text") == "Queued: waiting for a worker."
    page.click("#cancel-button")
    page.wait_for_selector("#job-status.cancelled")
    page.wait_for_function("document.getElementById('progress-text').textContent === 'Cancelled before it started.'")
    page.wait_for_function("document.getElementById('viewer-message').textContent === 'Cancelled: there is no result.'")
    assert page.is_hidden("#cancel-button")

    # the running one: iterating, then cancelled where it stood
    page.evaluate(f"location.hash = 'job={running}'")
    page.wait_for_function("document.getElementById('progress-text').textContent.startsWith('Iteration')")
    page.click("#cancel-button")
    page.wait_for_selector("#job-status.cancelled", timeout=60000)  # a starved worker (a loaded machine) stops late
    page.wait_for_function("/^Cancelled at iteration \\d+ \\/ 400\\.$/.test("
                           "document.getElementById('progress-text').textContent)")
    page.wait_for_function("document.getElementById('viewer-message').textContent === 'Cancelled: there is no result.'")
    assert "left" not in page.inner_text("#progress-text")

    # the list's Delete asks first: declined, nothing happens; accepted, the row offers Undo for 5 s
    asked = []

    def answer(accept):
        page.once("dialog", lambda d: (asked.append(d.message), d.accept() if accept else d.dismiss()))
    answer(False)
    page.click(f"#job-rows button[data-action='delete'][data-job='{running}']")
    assert len(asked) == 1 and asked[0].startswith(f"Delete job {EXAMPLE} ({running})"), asked
    assert page.is_visible(f"#job-rows button[data-action='delete'][data-job='{running}']")
    answer(True)
    page.click(f"#job-rows button[data-action='delete'][data-job='{running}']")
    page.click(f"#job-rows tr.deleting button[data-action='undo'][data-job='{running}']")  # undone: it stays
    page.wait_for_selector(f"#job-rows button[data-action='delete'][data-job='{running}']")
    # then the waiting one, deleted: its row leaves once the undo time is over, with every file (DELETE ?purge=true)
    answer(True)
    clicked = time.monotonic()
    page.click(f"#job-rows button[data-action='delete'][data-job='{waiting}']")
    page.wait_for_selector(f"#job-rows tr.deleting[data-job='{waiting}']")
    if os.environ.get("STUDIO_SCREENSHOTS"):
        page.locator("table.job-list").screenshot(path=str(Path(os.environ["STUDIO_SCREENSHOTS"]) / "studio-delete-undo.png"))
    assert client.get(f"/v1/jobs/{waiting}").status_code == 200  # not yet sent
    page.wait_for_selector(f"#job-rows tr[data-job='{waiting}']", state="detached", timeout=15000)
    assert time.monotonic() - clicked >= 5 and len(asked) == 3
    assert client.get(f"/v1/jobs/{waiting}").status_code == 404
    assert client.get(f"/v1/jobs/{running}").status_code == 200  # its Undo, pressed before, held
    assert "deleted" in page.inner_text("#jobs-note")


def test_drop_a_contact_group_and_resolve(page, client, one_worker):
    job_id = finished_job(client, BELLY)
    dropped = "belly~hand_l:0"
    page.evaluate(f"location.hash = 'job={job_id}'")
    assert_three_meshes(page, job_id)
    page.wait_for_function(f"document.getElementById('contact-rows').dataset.job === '{job_id}' && "
                           "document.getElementById('contact-rows').dataset.measured === 'true'")
    assert sorted(page.eval_on_selector_all("#contact-rows tr", "rows => rows.map((r) => r.dataset.group)")) == [
        "belly~forearm_l:0", dropped, "foot_l~ground:0", "foot_r~ground:0"]
    row = page.locator(f"#contact-rows tr[data-group='{dropped}']")
    assert "%" in row.inner_text()  # kept share of a finished job

    # hover: a marker on the source pose and the result, the group's own vertices (/contacts?vertices=true) blue
    listed = {g["id"]: g for g in client.get(f"/v1/jobs/{job_id}/contacts?vertices=true").json()["groups"]}
    assert all(0 < len(g["vertex_ids"]) <= g["vertices"] for g in listed.values()), listed
    assert all(g["vertex_ids"] is None for g in client.get(f"/v1/jobs/{job_id}/contacts").json()["groups"])
    row.hover()
    summary = page.evaluate("studio.viewer.summary()")
    assert summary["source_pose"]["marker"] and summary["result"]["marker"], summary
    assert summary["source_pose"]["group"] == len(listed[dropped]["vertex_ids"]), summary
    page.uncheck(f"#contact-rows input[data-group='{dropped}']")
    screenshot(page, "studio-contacts.png")
    page.mouse.move(0, 0)
    assert not page.evaluate("studio.viewer.summary()")["source_pose"]["marker"]

    page.click("#resolve-button")
    page.wait_for_function(f"location.hash.startsWith('#job=') && location.hash !== '#job={job_id}'")
    second = page.evaluate("location.hash.slice(5)")
    assert_three_meshes(page, second)
    # the second job's page: its earlier job linked, the group unticked, the Before column from the first job
    assert page.get_attribute("#from-job-link", "href") == f"#job={job_id}"
    page.wait_for_function(f"document.getElementById('contact-rows').dataset.job === '{second}' && "
                           "document.getElementById('contact-rows').dataset.measured === 'true'")
    assert not page.is_checked(f"#contact-rows input[data-group='{dropped}']")
    assert page.is_visible("#contacts-before-head")
    report = client.get(f"/v1/jobs/{second}/contacts").json()
    held = {g["id"]: g["held"] for g in report["groups"]}
    assert report["measured"] and held[dropped] is False and all(v for k, v in held.items() if k != dropped), held
    assert client.get(f"/v1/jobs/{second}").json()["from_job"] == job_id
    page.mouse.move(0, 0)
    screenshot(page, "studio-resolved.png")


TEXTURED = "shoulder_rub_medium_textured.glb"  # examples/targets/: anny's UV map and a texture, 14,898 vertices


def texture_size(path) -> list[int]:
    """[width, height] of the base colour texture of a textured GLB, as the file has it."""
    from solver.io.meshes import read_trimesh
    return list(read_trimesh(path).visual.material.baseColorTexture.size)


def test_textured_target_result_draws_its_texture(browser, api_url, client, one_worker, case_files):
    """A job onto the textured target of another mesh (3 iterations): the target and the result views draw the
    target's texture, Texture off draws them in the page's colours (other pixels), and with the highlights
    coloured the result is plain again while the target keeps its texture."""
    from service_helpers import REPO, submit, wait_status
    target = REPO / "examples" / "targets" / TEXTURED
    job_id = submit(client, {**case_files, "target_rest": target}, max_iterations=3)["id"]
    wait_status(client, job_id, ("finished",), timeout=90)
    size = texture_size(target)
    with studio(browser, api_url, f"/#job={job_id}") as page:
        assert_three_meshes(page, job_id)
        summary = page.evaluate("studio.viewer.summary()")
        assert summary["result"]["texture"] == summary["target_rest"]["texture"] == size, summary
        assert summary["source_pose"]["texture"] is None, summary
        assert page.is_enabled("#texture-toggle") and page.is_checked("#texture-toggle")
        textured = np.array_split(pixels(page.locator("#viewer-canvas")), 3, axis=1)
        screenshot(page, "studio-textured.png")
        page.uncheck("#texture-toggle")
        summary = page.evaluate("studio.viewer.summary()")
        assert summary["result"]["texture"] is None and summary["target_rest"]["texture"] is None, summary
        plain = np.array_split(pixels(page.locator("#viewer-canvas")), 3, axis=1)
        for k, name in ((1, "target"), (2, "result")):
            changed = (np.abs(textured[k] - plain[k]).max(axis=2) > 40).mean()
            assert changed > 0.01, f"the {name} view looks the same with Texture on and off ({changed:.4f})"
        assert np.abs(textured[0] - plain[0]).max() < 10, "the untextured source view changed"
        page.check("#texture-toggle")
        page.check("#highlight-toggle")
        summary = page.evaluate("studio.viewer.summary()")
        assert summary["result"]["texture"] is None and summary["target_rest"]["texture"] == size, summary
        page.uncheck("#highlight-toggle")
        assert page.evaluate("studio.viewer.summary()")["result"]["texture"] == size


def plays_in_step(page, fps: int, frames: int, reach: int) -> dict:
    """Play the open sequence job at ``fps`` until frame ``reach``, pause, then go to its last frame by keyboard:
    source and result show the same frame each time; the viewer's summary at the last frame."""
    page.fill("#play-fps", str(fps))
    page.click("#play-button")
    page.wait_for_function(f"Number(document.getElementById('timeline').dataset.frame) >= {reach}", timeout=20000)
    page.click("#play-button")  # pause
    shown = int(page.get_attribute("#timeline", "data-frame"))
    summary = page.evaluate("studio.viewer.summary()")
    assert summary["source_pose"]["frame"] == summary["result"]["frame"] == shown, summary
    page.focus("#frame-slider")
    page.keyboard.press("End")
    page.wait_for_function(f"document.getElementById('timeline').dataset.frame === '{frames - 1}'")
    summary = page.evaluate("studio.viewer.summary()")
    assert summary["source_pose"]["frame"] == summary["result"]["frame"] == frames - 1, summary
    return summary


# every text #progress-text shows from now on, in window.progressTexts
SEEN_TEXTS = """() => {
  window.progressTexts = [];
  const text = document.getElementById('progress-text');
  new MutationObserver(() => window.progressTexts.push(text.textContent))
    .observe(text, {childList: true, characterData: true, subtree: true});
}"""


def test_sequence_upload_plays_in_step(page, one_worker, tmp_path):
    """An animation through the page: frames uploaded (8 frames of the bundled walk, as .npz), per-frame
    progress, then the source frames and the animated result play in step with the per-frame quality chart."""
    from sequence_helpers import walk
    from solver.io.meshes import mesh_bytes
    from solver.io.sequences import npz_bytes
    c = walk()
    files = {"source_rest": ("rest.ply", mesh_bytes(c.source_rest, c.faces, "ply")),
             "target_rest": ("target.ply", mesh_bytes(c.target_rest, c.faces, "ply")),
             "segmentation": ("seg.json", json.dumps(c.segmentation).encode()),
             "source_frames": ("walk8.npz", npz_bytes(c.frames[:8], c.faces, 30.0))}
    for field, (name, data) in files.items():
        (tmp_path / name).write_bytes(data)
    # the bundled animations are listed too, under their own group
    page.wait_for_selector("#example optgroup[label='Animations'] option[value='walk_thin_to_big']", state="attached")
    page.select_option("#example", "walk_thin_to_big")
    assert page.is_visible("#sequence-options") and page.is_hidden("#snapshot_every")
    assert "36 frames at 30" in page.inner_text("#example-description")
    page.check("#source-files")
    page.check("#motion-frames")
    assert page.is_hidden("#source_pose") and page.is_visible("#source_frames") and page.is_hidden("#snapshot_every")
    for field, (name, _) in files.items():
        page.set_input_files(f"#{field}", str(tmp_path / name))
    page.fill("#max_iterations", "6")
    page.fill("#quality_every", "2")
    page.evaluate(SEEN_TEXTS)
    # one column at 800 px: the page scrolls to the job once submitted
    page.set_viewport_size({"width": 800, "height": 900})
    page.click("#submit-button")
    page.wait_for_function("location.hash.startsWith('#job=')")
    job_id = page.evaluate("location.hash.slice(5)")
    page.wait_for_function("Math.abs(document.getElementById('job-view').getBoundingClientRect().top) < 50")
    assert page.evaluate("window.scrollY") > 500
    page.set_viewport_size({"width": 1440, "height": 1000})

    # the source frames play before the result exists; progress counts frames
    page.wait_for_selector("#timeline:not([hidden])", timeout=30000)
    assert page.get_attribute("#frame-slider", "max") == "7"
    page.wait_for_function("/Frame \\d+ \\/ 8 solved|Finished|Measuring|Writing/.test("
                           "document.getElementById('progress-text').textContent)", timeout=30000)
    page.wait_for_selector("#job-status.finished", timeout=90000)
    page.wait_for_function(f"document.getElementById('viewer').dataset.loaded === 'result' && "
                           f"document.getElementById('viewer').dataset.job === '{job_id}'", timeout=30000)
    assert page.inner_text("#progress-text").startswith("Finished: 8 frames")
    texts = page.evaluate("window.progressTexts")
    counts = [t for t in texts if t.startswith("Frame ")]
    assert counts and all(re.match(r"Frame [0-8] / 8 solved", t) for t in counts), texts
    finishing = [t for t in texts if t.startswith(("Writing", "Measuring"))]
    assert finishing and all(re.search(r"\d+ % \(\d of \d finishing steps done\)$", t) for t in finishing), texts
    summary = page.evaluate("studio.viewer.summary()")
    assert summary["source_pose"]["frame"] == 0 and summary["result"]["frame"] == 0, summary
    assert page.is_hidden("#energy-box") and page.is_hidden("#dl-obj")
    assert page.get_attribute("#dl-npz", "href") == f"/v1/jobs/{job_id}/result.npz"
    assert "Foot sliding" in page.inner_text("#quality")
    assert int(page.get_attribute("#frame-chart", "data-rows")) >= 2  # penetrations, ground contacts, foot slide

    # play: the displayed frame advances, source and result together, and the meshes move
    summary = plays_in_step(page, fps=10, frames=8, reach=3)
    before = pixels(page.locator("#viewer-canvas"))
    page.keyboard.press("Home")
    page.wait_for_function("document.getElementById('timeline').dataset.frame === '0'")
    assert page.get_attribute("#frame-slider", "aria-valuetext") == "Frame 1 of 8"
    first = page.evaluate("studio.viewer.summary()")
    moved = np.linalg.norm(np.subtract(summary["result"]["centroid"], first["result"]["centroid"]))
    assert moved > 0.01, f"the result moved {moved:.4f} m from frame 0 to frame 7"
    after = np.array_split(pixels(page.locator("#viewer-canvas")), 3, axis=1)
    assert np.abs(np.array_split(before, 3, axis=1)[2] - after[2]).mean() > 0.5, "the result view did not change"
    page.evaluate("document.activeElement.blur()")
    screenshot(page, "studio-sequence.png")


def test_bundled_sequence_plays(page, client, one_worker):
    """A bundled animation picked from the list: its source frames play while the job runs (the displayed frame
    advances, the mesh moves), then the job is cancelled."""
    page.wait_for_selector("#example optgroup[label='Animations'] option[value='walk_thin_to_big']", state="attached")
    page.select_option("#example", "walk_thin_to_big")
    page.fill("#max_iterations", "3")
    page.click("#submit-button")
    page.wait_for_function("location.hash.startsWith('#job=')")
    job_id = page.evaluate("location.hash.slice(5)")
    try:
        page.wait_for_selector("#timeline:not([hidden])", timeout=30000)
        assert page.get_attribute("#frame-slider", "max") == "35"
        # progress counts the clip's own 36 frames (its 3 chunks solve 48, their warm-up overlaps included)
        page.wait_for_function("/^Frame \\d+ \\/ 36 solved/.test(document.getElementById('progress-text').textContent)",
                               timeout=30000)
        first = page.evaluate("studio.viewer.summary()")["source_pose"]
        before = np.array_split(pixels(page.locator("#viewer-canvas")), 3, axis=1)[0]
        page.fill("#play-fps", "10")
        page.click("#play-button")
        page.wait_for_function("Number(document.getElementById('timeline').dataset.frame) >= 5", timeout=20000)
        page.click("#play-button")  # pause: the timeline settles on the frame the views show (one may be drawing)
        page.wait_for_function("studio.viewer.summary().source_pose.frame === "
                               "Number(document.getElementById('timeline').dataset.frame)", timeout=10000)
        shown = int(page.get_attribute("#timeline", "data-frame"))
        now = page.evaluate("studio.viewer.summary()")["source_pose"]
        assert first["frame"] == 0 and now["frame"] == shown >= 4, (first, now)
        assert page.get_attribute("#frame-slider", "aria-valuetext") == f"Frame {shown + 1} of 36"
        moved = np.linalg.norm(np.subtract(now["centroid"], first["centroid"]))
        assert moved > 0.005, f"the walk's source moved {moved:.4f} m from frame 0 to frame {shown}"
        after = np.array_split(pixels(page.locator("#viewer-canvas")), 3, axis=1)[0]
        assert np.abs(before - after).mean() > 0.5, "the source view did not change"
    finally:
        client.delete(f"/v1/jobs/{job_id}")


def test_animated_character_upload_plays_on_a_target_of_its_own_mesh(page, one_worker, client):
    """A skinned, animated character (the bundled skinned anny) uploaded through *Animated character* with its
    joint_parts map, onto a textured target of another topology: no source rest asked for, the job plays its
    skinned frames, then the result on the target's own 14,898 vertices, in step."""
    from service_helpers import REPO
    skinned = REPO / "examples" / "skinned" / "walk_thin_to_big"
    target = REPO / "examples" / "targets" / TEXTURED
    page.check("#source-files")
    page.check("#motion-animated")
    assert page.is_hidden("#source_rest") and page.is_hidden("#source_pose") and page.is_hidden("#source_frames")
    assert page.is_visible("#source_animated") and page.is_visible("#joint_parts")
    assert page.is_visible("#segmentation-hint")  # optional: the skin's weights
    page.set_input_files("#source_animated", str(skinned / "character.glb"))
    page.set_input_files("#joint_parts", str(skinned / "joint_parts.json"))
    page.set_input_files("#target_rest", str(target))
    page.fill("#max_iterations", "3")
    page.fill("#fps", "4")  # the 1.17 s walk sampled at 4 fps
    page.click("#submit-button")
    page.wait_for_function("location.hash.startsWith('#job=')")
    job_id = page.evaluate("location.hash.slice(5)")
    frames = client.get(f"/v1/jobs/{job_id}").json()["frames"]
    assert frames == 5
    page.wait_for_selector("#timeline:not([hidden])", timeout=30000)
    assert page.get_attribute("#frame-slider", "max") == str(frames - 1)
    page.wait_for_selector("#job-status.finished", timeout=120000)
    page.wait_for_function(f"document.getElementById('viewer').dataset.loaded === 'result' && "
                           f"document.getElementById('viewer').dataset.job === '{job_id}'", timeout=30000)
    assert "character.glb → shoulder_rub_medium_textured.glb" in page.inner_text("#job-rows")
    first = page.evaluate("studio.viewer.summary()")
    assert first["source_pose"]["vertices"] == 13718 and first["result"]["vertices"] == 14898, first
    assert first["source_pose"]["frame"] == first["result"]["frame"] == 0, first
    assert first["result"]["texture"] == first["target_rest"]["texture"] == texture_size(target), first
    last = plays_in_step(page, fps=2, frames=frames, reach=1)  # slow: 5 frames loop in 2.5 s
    assert last["result"]["texture"] == texture_size(target), last  # the texture plays with the frames
    moved = np.linalg.norm(np.subtract(last["result"]["centroid"], first["result"]["centroid"]))
    assert moved > 0.005, f"the result moved {moved:.4f} m from frame 0 to frame {frames - 1}"


PLAY_SKELETAL = """async ({url, times}) => {
  const THREE = await import('three');
  const { GLTFLoader } = await import('three/addons/loaders/GLTFLoader.js');
  const gltf = await new GLTFLoader().loadAsync(url);
  const meshes = [];
  gltf.scene.traverse(o => { if (o.isSkinnedMesh) meshes.push(o); });
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const action = mixer.clipAction(gltf.animations[0]);
  action.setLoop(THREE.LoopOnce, 1);  // the last key is the clip's end: held there, not wrapped to the first
  action.clampWhenFinished = true;
  action.play();
  const frames = [];
  for (const t of times) {
    mixer.setTime(t);
    gltf.scene.updateMatrixWorld(true);
    const points = [], v = new THREE.Vector3();
    for (const mesh of meshes) {
      mesh.skeleton.update();
      for (let i = 0; i < mesh.geometry.attributes.position.count; i++) {
        mesh.getVertexPosition(i, v);
        v.applyMatrix4(mesh.matrixWorld);
        points.push(v.x, v.y, v.z);
      }
    }
    frames.push(points);
  }
  return {clips: gltf.animations.map(a => a.name), bones: meshes.map(m => m.skeleton.bones.length),
          morphs: meshes.map(m => (m.morphTargetInfluences || []).length), frames};
}"""


def test_three_js_plays_a_skeletal_result_as_delivered(page, api_url):
    """The skeletal GLB in the page's own three.js (GLTFLoader, AnimationMixer): skinned meshes on the target's
    52 bones, the correctives as morph targets driven by the clip, and at every sampled frame the skinned
    vertices where our reader (and Blender) put them."""
    from scipy.spatial import cKDTree
    from service_helpers import REPO
    from solver.io.sequences import read_sequence
    from solver.io.skinning import read_animated_source
    from solver.rig.delivery import skeletal_result
    from solver.rig.skeletal_glb import skeletal_glb
    studio = REPO / "examples" / "studio" / "hand_on_hip_knee_bend"
    data = (studio / "target.glb").read_bytes()
    skinned, clip, _ = read_animated_source(data, "target.glb", animation="HandOnHip")
    wanted = clip.frames.copy()
    wanted[10:16] *= 1.002  # what its bones cannot give: correctives on those frames
    glb = skeletal_glb(data, "target.glb", skinned, skeletal_result(skinned, wanted, 0.001), 24.0)
    page.route("**/skeletal-result.glb", lambda route: route.fulfill(body=glb, content_type="model/gltf-binary"))
    frames = [0, 12, 23]
    found = page.evaluate(PLAY_SKELETAL, {"url": f"{api_url}/skeletal-result.glb", "times": [k / 24 for k in frames]})
    assert found["clips"] == ["retargeted"] and found["bones"] == [52, 52] and min(found["morphs"]) > 0
    ours = read_sequence(glb, "result.glb").frames
    for k, points in zip(frames, found["frames"]):  # (three.js orders the meshes its own way: as point sets)
        points = np.asarray(points).reshape(-1, 3)
        assert len(points) == ours.shape[1]
        assert cKDTree(ours[k]).query(points)[0].max() < 1e-4 and cKDTree(points).query(ours[k])[0].max() < 1e-4


# the skeletal result as the page shows it: every delivered vertex (world space, m), its bones' world positions
# and its skinned meshes' bounding boxes (world space, m), at the frame shown
SKELETAL_FRAME = """async () => {
  const THREE = await import('three');
  const rig = studio.viewer.meshes.result.userData.rig, v = new THREE.Vector3();
  const vertices = [];
  for (let i = 0; i < rig.vertexCount; i++) vertices.push(...rig.vertexPosition(i, v).toArray());
  const skinned = rig.parts.filter((m) => m.isSkinnedMesh);
  return {vertices, bones: skinned[0].skeleton.bones.map((b) => b.getWorldPosition(v).toArray()),
          boxes: skinned.map((m) => {
            m.computeBoundingBox();
            const box = m.boundingBox.clone().applyMatrix4(m.matrixWorld);
            return [...box.min.toArray(), ...box.max.toArray()];
          })};
}"""


def go_to_frame(page, k: int) -> None:
    """Frame k by keyboard on the frame slider (Home, then k steps right)."""
    page.focus("#frame-slider")
    page.keyboard.press("Home")
    for _ in range(k):
        page.keyboard.press("ArrowRight")
    page.wait_for_function(f"document.getElementById('timeline').dataset.frame === '{k}'")


def test_a_skeletal_result_plays_on_the_targets_skeleton(browser, api_url, client, one_worker):
    """The bundled studio characters (skinned source, skinned target; 4 frames at 4 fps): the result view plays
    result.glb itself, the target's own file on its 52 joints with an AnimationMixer, stepped by the frame slider
    and Play with the source frames and the per-frame chart; at each frame the mixer is at the frame's key, the
    bones and the skinned meshes' bounds move, the view's pixels change, and every vertex as skinned (after the
    correctives) is the `?rig=vertex` GLB's frame to 1 mm."""
    from sequence_helpers import FAST
    from service_helpers import REPO, wait_status
    from solver.io.sequences import read_sequence
    characters = REPO / "examples" / "studio" / "hand_on_hip_knee_bend"
    files = {"source_animated": ("thin.glb", (characters / "character.glb").read_bytes()),
             "target_rest": ("big.glb", (characters / "target.glb").read_bytes())}
    sequence = {"fps": 4, "warm_max_iterations": 1, "warm_min_iterations": 1, "quality_every": 3}
    r = client.post("/v1/jobs", files=files, data={"options": json.dumps({**FAST, "max_iterations": 3}),
                                                   "sequence": json.dumps(sequence)})
    assert r.status_code == 202, r.text
    done = wait_status(client, r.json()["id"], ("finished", "failed"), timeout=180)
    assert done["status"] == "finished", done
    job_id, frames, fps = done["id"], done["frames"], done["fps"]
    vertex = read_sequence(client.get(done["links"]["result_glb"] + "?rig=vertex").content, "vertex.glb").frames

    with studio(browser, api_url, f"/#job={job_id}") as page:
        plays_on_its_skeleton(page, job_id, frames, fps, vertex)


def plays_on_its_skeleton(page, job_id: str, frames: int, fps: float, vertex: np.ndarray) -> None:
    """The open skeletal job (``vertex``: its ``?rig=vertex`` frames, (F, n, 3)) plays on its skeleton."""
    page.wait_for_function(f"document.getElementById('viewer').dataset.loaded === 'result' && "
                           f"document.getElementById('viewer').dataset.job === '{job_id}'", timeout=30000)
    summary = page.evaluate("studio.viewer.summary()")
    assert summary["result"]["rig"]["joints"] == 52 and summary["result"]["vertices"] == vertex.shape[1], summary
    assert summary["source_pose"]["rig"] is None  # the source frames stay vertex animation
    assert page.inner_text("#result-label") == "Result · on its skeleton (52 joints)"
    assert page.get_attribute("#frame-slider", "max") == str(frames - 1) and frames == len(vertex) == 4

    shown = {}
    for k in (0, frames - 1, 1):  # backwards as well as forwards
        go_to_frame(page, k)
        summary = page.evaluate("studio.viewer.summary()")
        rig = summary["result"]["rig"]
        assert summary["source_pose"]["frame"] == summary["result"]["frame"] == k, summary
        assert abs(rig["time"] - k / fps) < 1e-6 and rig["key"] == pytest.approx(k / fps, abs=1e-6), rig
        assert page.get_attribute("#frame-chart", "data-frame") == str(k)
        shown[k] = {**page.evaluate(SKELETAL_FRAME), "pixels": pixels(page.locator("#viewer-canvas"))}
        found = np.asarray(shown[k]["vertices"]).reshape(-1, 3)
        gap = np.linalg.norm(found - vertex[k], axis=1)
        assert gap.max() < 1e-3, \
            f"frame {k}: skinned {gap.max() * 1000:.2f} mm from the vertex GLB's (vertex {gap.argmax()})"
    first, last = shown[0], shown[frames - 1]
    bone = np.linalg.norm(np.subtract(last["bones"], first["bones"]), axis=1)
    assert bone.max() > 0.05, f"the bones moved {bone.max():.3f} m at most from frame 0 to frame {frames - 1}"
    assert np.abs(np.subtract(last["boxes"], first["boxes"])).max() > 0.01, (first["boxes"], last["boxes"])
    result_view = [np.array_split(s["pixels"], 3, axis=1)[2] for s in (first, last)]
    assert np.abs(result_view[0] - result_view[1]).mean() > 0.5, "the result view did not change"
    assert int(page.get_attribute("#frame-chart", "data-rows")) >= 1
    # Texture on (the default) draws the target's own materials (its skin and steel colours), off the page's
    assert page.is_enabled("#texture-toggle") and page.is_checked("#texture-toggle")
    page.uncheck("#texture-toggle")
    plain = np.array_split(pixels(page.locator("#viewer-canvas")), 3, axis=1)[2]
    page.check("#texture-toggle")
    own = np.array_split(pixels(page.locator("#viewer-canvas")), 3, axis=1)[2]
    assert np.abs(own - plain).mean() > 0.5, "the result's own materials look as the page's colours"

    # Play: the mixer follows the frames shown, in step with the source frames
    summary = plays_in_step(page, fps=2, frames=frames, reach=2)
    assert abs(summary["result"]["rig"]["time"] - (frames - 1) / fps) < 1e-6, summary
    reviews_frame_by_frame(page, frames, fps)
    page.evaluate("document.activeElement.blur()")
    screenshot(page, "studio-skeletal.png")


def reviews_frame_by_frame(page, frames: int, fps: float) -> None:
    """The animator's controls on the open sequence job (finished, measured every 3rd frame): steps back and
    forward (wrapping with Loop on, held at the ends with it off), the clip's time of the frame shown, its
    figures beside it, a speed, and Play with Loop off stopping at the last frame."""
    def shown():
        return int(page.get_attribute("#timeline", "data-frame")), page.inner_text("#frame-value")
    go_to_frame(page, 0)
    assert page.is_checked("#loop-toggle") and shown() == (0, f"1 / {frames} · 0.00 s")
    page.click("#step-forward")
    assert shown() == (1, f"2 / {frames} · {1 / fps:.2f} s")
    assert page.evaluate("studio.viewer.summary()")["result"]["rig"]["time"] == pytest.approx(1 / fps, abs=1e-6)
    figures = page.locator("#frame-figures")
    assert figures.get_attribute("data-measured") == "false" and "not measured on this frame (one in 3 is)" in figures.inner_text()
    page.click("#step-back")
    page.click("#step-back")  # Loop on: from the first frame to the last
    assert shown() == (frames - 1, f"{frames} / {frames} · {(frames - 1) / fps:.2f} s")
    assert figures.get_attribute("data-measured") == "true" and "Penetrating vertices" in figures.inner_text()
    page.uncheck("#loop-toggle")
    page.click("#step-forward")  # Loop off: it stays on the last frame
    assert shown()[0] == frames - 1
    page.keyboard.press(",")  # the keys , and . step too
    assert shown()[0] == frames - 2
    # speed: half the clip's rate; Play, Loop off, plays to the last frame once and stops there
    page.select_option("#play-speed", "0.5")
    assert float(page.input_value("#play-fps")) == fps / 2
    go_to_frame(page, 0)
    page.evaluate("document.activeElement.blur()")
    started = time.monotonic()
    page.click("#play-button")
    page.wait_for_function("document.getElementById('play-button').getAttribute('aria-pressed') === 'false'",
                           timeout=20000)
    assert shown()[0] == frames - 1 and time.monotonic() - started >= (frames - 1) / (fps / 2) * 0.9
    page.check("#loop-toggle")
