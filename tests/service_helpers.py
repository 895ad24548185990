"""Helpers the service and worker tests share (fixtures are in conftest.py)."""
import json
import shutil
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = "step_contact_free"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout: float, interval: float = 0.1, what: str = "condition"):
    """Poll ``predicate`` until it returns something truthy; that value, or AssertionError after ``timeout``."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)


@contextmanager
def serve(settings):
    """Serve create_app(settings) with a real uvicorn server in a thread; yields its base URL."""
    import uvicorn

    from service.app import create_app
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started, 20, what="uvicorn to start")
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(10)


def upload(files: dict[str, Path], replace: dict | None = None) -> dict:
    """httpx ``files=`` for a submission; ``replace`` maps a field to (filename, bytes)."""
    parts = {field: (path.name, path.read_bytes()) for field, path in files.items()}
    parts.update(replace or {})
    return parts


def submit(client: httpx.Client, files: dict[str, Path], **options) -> dict:
    """Submit the case files with ``options``; the 202 body."""
    r = client.post("/v1/jobs", files=upload(files), data={"options": json.dumps(options)})
    assert r.status_code == 202, r.text
    return r.json()


def wait_status(client: httpx.Client, job_id: str, statuses, timeout: float = 60) -> dict:
    """Poll GET /v1/jobs/{id} until its status is one of ``statuses``."""
    def check():
        body = client.get(f"/v1/jobs/{job_id}").json()
        return body if body["status"] in statuses else None
    return wait_for(check, timeout, what=f"job {job_id} to be {statuses}")


def cli(args, env, cwd):
    """Run the `cli` package (the service client) as a subprocess; its CompletedProcess."""
    return subprocess.run([sys.executable, "-c", "import sys, cli; sys.exit(cli.main())", *args], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def gltf_report(path) -> dict:
    """The Khronos glTF validator's report on ``path`` (tests/js/gltf_validate.mjs), as a dict."""
    node = shutil.which("node")
    if node is None or not (REPO / "node_modules" / "gltf-validator").exists():
        pytest.fail("the glTF validator is not installed: run `npm ci` in the repository")
    out = subprocess.run([node, str(REPO / "tests" / "js" / "gltf_validate.mjs"), str(path)], capture_output=True,
                         check=True, timeout=60)
    return json.loads(out.stdout)
