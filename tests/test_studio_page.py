"""The studio web page in a real headless Chromium (Debian's ``chromium``), driven by Playwright.

Submits a bundled example through the page, sees the progress bar move and the energy chart draw, the
result rendered in the 3D viewer (pixels, not just a canvas element), downloads a GLB the Khronos
validator accepts; and submits a bad file to see the API's reason next to its field. Every request the
page makes must stay on the loopback server: no CDN.

STUDIO_SCREENSHOTS=docs/screenshots makes the first test save the page during and after the job
(the PNGs docs/web.md shows).
"""
import io
import json
import os
import shutil
import subprocess
import time
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest

from service_helpers import REPO, wait_for

CHROMIUM = Path(os.environ.get("STUDIO_CHROMIUM", "/usr/bin/chromium"))
# Software WebGL (SwiftShader) so three.js renders without a GPU; nothing phones home.
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-dev-shm-usage"]
EXAMPLE = "hands_on_hips_thin_to_big"  # it has contacts: the highlight toggle has green to show
ITERATIONS = 30

sync_api = pytest.importorskip("playwright.sync_api", reason="pip install -e '.[dev]' (playwright)")
if not CHROMIUM.exists() and os.environ.get("CI"):
    pytest.fail(f"no Chromium at {CHROMIUM}: .ci/run installs it", pytrace=False)
if not CHROMIUM.exists():
    pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium; .ci/run does)", allow_module_level=True)


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
        yield b
        b.close()


@pytest.fixture
def page(browser, api_url):
    """A page at the studio; fails the test if it requests anything but the API server or logs an error."""
    context = browser.new_context(viewport={"width": 1440, "height": 1000}, accept_downloads=True)
    page = context.new_page()
    foreign, errors = [], []
    host = urlparse(api_url).netloc

    def guard(route):
        url = urlparse(route.request.url)
        if url.scheme in ("http", "https") and url.netloc != host:
            foreign.append(route.request.url)
            return route.abort()
        return route.continue_()

    page.route("**/*", guard)
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    # the browser logs every 4xx answer; those the page expects (422 of a bad file, 409 before the first
    # energies) are the API speaking, not page errors
    expected = "Failed to load resource: the server responded with a status of 4"
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" and not m.text.startswith(expected)
            else None)
    page.goto(api_url + "/")
    yield page
    context.close()
    assert not foreign, f"the page fetched outside the service: {foreign}"
    assert not errors, f"page errors: {errors}"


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


def validate_glb(path: Path) -> dict:
    node = shutil.which("node")
    assert node and (REPO / "node_modules" / "gltf-validator").exists(), "run `npm ci`"
    out = subprocess.run([node, str(REPO / "tests" / "gltf_validate.mjs"), str(path)], capture_output=True,
                         check=True, timeout=60)
    return json.loads(out.stdout)


def test_submit_example_watch_compare_download(page, one_worker, tmp_path):
    started = time.monotonic()
    page.wait_for_selector(f"#example option[value='{EXAMPLE}']", state="attached")
    page.select_option("#example", EXAMPLE)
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
    page.keyboard.press("End")
    page.wait_for_function("document.getElementById('result-label').textContent === 'Result'")
    page.evaluate("document.activeElement.blur()")  # no focus ring in the picture
    screenshot(page, "studio-finished.png")

    # download the GLB through its link; it validates
    with page.expect_download() as download:
        page.click("#dl-glb")
    path = tmp_path / "result.glb"
    download.value.save_as(path)
    report = validate_glb(path)
    assert report["issues"]["numErrors"] == 0, report["issues"]
    csv_href = page.get_attribute("#dl-csv", "href")
    assert csv_href == f"/v1/jobs/{job_id}/energy?format=csv"
    assert time.monotonic() - started < 75


def test_bad_file_shows_its_error_next_to_the_field(page, case_files, tmp_path):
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
