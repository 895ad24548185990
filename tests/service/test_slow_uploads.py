"""Slow uploads: headers announcing a body and a part of it, then silence (raw sockets, as an attacker or a dead
link would hold them), against a real API process (uvicorn, as `make up` runs it). Each is closed: with a 408
``timeout`` once no byte arrived for upload_idle_timeout_s, or at once past the caps on uploads in flight (429
``too_many_uploads`` for one client's, 503 ``busy`` for everyone's); no staging folder stays, and /healthz,
probed by a process of its own, answers within 100 ms while they come, are held and are closed.
"""
import json
import queue
import resource
import selectors
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

from jobstore.settings import Settings
from service_helpers import REPO, free_port, serve, upload, wait_for

IDLE_S = 2.0
STALLED = 2000
ONE_CLIENT = 200  # stalled uploads from 127.0.0.2 first, then the others from 19 more addresses in turn
ADDRESSES = 19  # (Linux routes all of 127/8 to lo)
PER_CLIENT = Settings.model_fields["max_uploads_per_client"].default  # the caps as deployed
IN_ALL = Settings.model_fields["max_uploads"].default
OPENED_PER_S = 500  # a steady stream: a flood of connections faster than one API process accepts them is the
# load balancer's or the firewall's to limit, not the API's
HEALTH_BUDGET_S = 0.1
BODY_START = (b'--cut\r\nContent-Disposition: form-data; name="source_rest"; filename="rest.obj"\r\n\r\n'
              + b"v 0 0 0\n" * 200)
# the /healthz probe: a process of its own (this one is busy opening sockets), a fresh connection every 20 ms;
# prints [[monotonic time sent, seconds to the answer, status], ...] when its stdin closes
PROBE = """
import http.client, json, sys, threading, time
port, found, done = int(sys.argv[1]), [], threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
while not done.wait(0.02):
    sent = time.monotonic()
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        connection.request("GET", "/healthz")
        status = connection.getresponse().status
    except OSError:
        status = 0
    finally:
        connection.close()
    found.append([sent, time.monotonic() - sent, status])
print(json.dumps(found))
"""


def stalled_request(key: str | None = None) -> bytes:
    """Headers announcing a 100,000-byte multipart body (with API key ``key``), then its first part's first
    1.7 KB."""
    auth = b"X-API-Key: %s\r\n" % key.encode() if key else b""
    return (b"POST /v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\n%sContent-Type: multipart/form-data; boundary=cut\r\n"
            b"Content-Length: 100000\r\n\r\n" % auth + BODY_START)


@pytest.fixture(scope="module", autouse=True)
def enough_file_descriptors():
    """2,000 client sockets here and as many in the API (its child inherits the limit): the soft limit raised."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, max(soft, 4 * STALLED + 1024)), hard))
    yield
    resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))


@contextmanager
def api_process(service_env: dict, storage: Path, **settings):
    """A uvicorn process serving the app with ``settings`` over the session's, on its own storage folder: its
    port."""
    port = free_port()
    env = {**service_env, "SHAPE_TRANSFER_STORAGE_DIR": str(storage),
           **{f"SHAPE_TRANSFER_{k.upper()}": str(v) for k, v in settings.items()}}
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "--factory", "service.app:create_app", "--host",
                             "127.0.0.1", "--port", str(port), "--log-level", "warning"], cwd=REPO, env=env)
    try:
        wait_for(lambda: _answers(port), 60, what="the API process to answer")
        yield port
    finally:
        proc.terminate()
        proc.wait(20)


def _answers(port: int) -> bool:
    try:
        return httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200
    except httpx.HTTPError:
        return False


@contextmanager
def health_probe(port: int):
    """The PROBE process for the block; yields the list its probes are put in at the end."""
    proc = subprocess.Popen([sys.executable, "-c", PROBE, str(port)], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    probes: list = []
    try:
        yield probes
    finally:
        out, _ = proc.communicate(b"", timeout=30)
        probes += json.loads(out)


class Stalled:
    """One stalled upload: its socket, when its last byte went out, what came back and when it was closed."""

    def __init__(self, port: int, source: str, key: str | None = None):
        self.sock = socket.create_connection(("127.0.0.1", port), source_address=(source, 0))
        self.sock.sendall(stalled_request(key))
        self.sent = time.monotonic()
        self.sock.setblocking(False)
        self.source, self.answer, self.closed = source, b"", None

    @property
    def status(self) -> int:
        """The answer's status, 0 for none."""
        return int(self.answer.split(b" ", 2)[1]) if self.answer else 0

    @property
    def headers(self) -> dict[str, str]:
        head = self.answer.split(b"\r\n\r\n", 1)[0].decode().split("\r\n")[1:]
        return {k.lower(): v.strip() for k, v in (line.split(":", 1) for line in head)}

    @property
    def detail(self) -> dict:
        return json.loads(self.answer.split(b"\r\n\r\n", 1)[1])["detail"]

    @property
    def held_s(self) -> float:
        return self.closed - self.sent


class Closes(threading.Thread):
    """Reads the answer of every upload put in ``opened`` until the API closes its connection."""

    def __init__(self):
        super().__init__(daemon=True)
        self.opened: queue.Queue[Stalled] = queue.Queue()
        self.selector = selectors.DefaultSelector()
        self.pending, self.done = 0, threading.Event()

    def run(self):
        while not (self.done.is_set() and self.pending == 0 and self.opened.empty()):
            while not self.opened.empty():
                upload = self.opened.get()
                self.selector.register(upload.sock, selectors.EVENT_READ, upload)
                self.pending += 1
            for key, _ in self.selector.select(timeout=0.01) if self.pending else ():
                self.read(key.data)

    def read(self, upload: Stalled):
        try:
            data = upload.sock.recv(65536)
        except ConnectionResetError:
            data = b""
        if data:
            upload.answer += data
            return
        upload.closed = time.monotonic()
        self.selector.unregister(upload.sock)
        upload.sock.close()
        self.pending -= 1


def open_stalled(port: int, sources: list[str], per_s: float, closes: Closes, batch: int = 10) -> list[Stalled]:
    """One stalled upload from each of ``sources`` (client addresses), in order, at ``per_s`` a second,
    ``batch`` at once, each watched by ``closes``."""
    opened, start = [], time.monotonic()
    for first in range(0, len(sources), batch):
        for source in sources[first:first + batch]:
            opened.append(Stalled(port, source))
            closes.opened.put(opened[-1])
        time.sleep(max(0.0, start + len(opened) / per_s - time.monotonic()))
    return opened


def test_stalled_uploads_are_closed_and_the_api_stays_responsive(service_env, tmp_path):
    """2,000 stalled uploads, 200 from one address then 1,800 from 19 others, at 500 a second, against the
    default caps (8 per client, 64 in all) and a 2 s idle timeout: 8 of the first 200 held, the rest of them
    refused at once (429: over that client's 8), then the others held up to 64 in all and the rest refused at
    once (503); each held one closed by a 408 once idle for 2 s, its slot taken by the next to come while they
    come. Every connection closed, no staging folder left, /healthz within 100 ms from the first connect to
    the last close."""
    storage = tmp_path / "storage"
    with api_process(service_env, storage, upload_idle_timeout_s=IDLE_S) as port:
        with health_probe(port) as probes:
            time.sleep(0.3)
            closes = Closes()
            closes.start()
            tic = time.monotonic()
            others = [f"127.0.0.{3 + k % ADDRESSES}" for k in range(STALLED - ONE_CLIENT)]
            uploads = open_stalled(port, ["127.0.0.2"] * ONE_CLIENT + others, OPENED_PER_S, closes)
            opened_s = time.monotonic() - tic
            closes.done.set()
            closes.join(IDLE_S + 10)
            time.sleep(0.3)
        left = sorted(p.name for p in (storage / "incoming").iterdir()) if (storage / "incoming").exists() else []

    assert not closes.is_alive(), f"{closes.pending} uploads were never closed"
    by_status = {s: [u for u in uploads if u.status == s] for s in {u.status for u in uploads}}
    counts = {s: len(v) for s, v in by_status.items()}
    assert set(by_status) <= {408, 429, 503}, counts
    timed_out, over_client, over_all = by_status.get(408, []), by_status.get(429, []), by_status.get(503, [])
    assert len(timed_out) >= IN_ALL and len(over_client) >= ONE_CLIENT - PER_CLIENT and over_all, counts
    for upload in timed_out:
        assert upload.detail["code"] == "timeout" and "upload_idle_timeout_s" in upload.detail["reason"]
        assert upload.headers["connection"] == "close"
    for upload, code, setting in [(u, "too_many_uploads", "max_uploads_per_client") for u in over_client] + \
                                 [(u, "busy", "max_uploads") for u in over_all]:
        assert upload.detail["code"] == code and setting in upload.detail["reason"]
        assert upload.headers["retry-after"] == str(int(IDLE_S)) and upload.headers["connection"] == "close"
    held = sorted(u.held_s for u in timed_out)
    refused = sorted(u.held_s for u in over_client + over_all)
    worst = max(latency for _, latency, _ in probes)
    print(f"\n{STALLED} stalled uploads opened in {opened_s:.2f} s: {len(timed_out)} closed by a 408 after "
          f"{held[0]:.2f}-{held[-1]:.2f} s, {len(over_client)} 429 and {len(over_all)} 503 after a median "
          f"{refused[len(refused) // 2] * 1000:.1f} ms (worst {refused[-1] * 1000:.0f} ms); /healthz: "
          f"{len(probes)} probes, worst {worst * 1000:.1f} ms")
    assert IDLE_S - 0.05 <= held[0] and held[-1] <= IDLE_S + 1.0, (held[0], held[-1])
    assert refused[-1] < 1.0, refused[-1]
    assert not left, f"staging folders left in incoming/: {left[:5]}"
    assert all(status == 200 for _, _, status in probes), [p for p in probes if p[2] != 200][:5]
    assert worst < HEALTH_BUDGET_S, f"/healthz took {worst * 1000:.0f} ms"


def test_uploads_are_counted_per_api_key_where_keys_are_set(settings, case_files, tmp_path):
    """With API keys, a key's uploads count together from whatever address (a third of key a's is refused from a
    new address), another key's apart (key b's is held from an address key a uses); a request with no key is
    answered 401 at once. Once the held ones have timed out, key a submits again."""
    keyed = settings.model_copy(update={"api_keys": ["key-a", "key-b"], "max_uploads_per_client": 2,
                                        "upload_idle_timeout_s": 1.0, "storage_dir": tmp_path / "storage"})
    with serve(keyed) as url:
        port = int(url.rsplit(":", 1)[1])
        closes = Closes()
        closes.start()
        held = [Stalled(port, "127.0.0.2", "key-a"), Stalled(port, "127.0.0.3", "key-a"),
                Stalled(port, "127.0.0.2", "key-b")]
        time.sleep(0.2)  # the API has taken them
        over, keyless = Stalled(port, "127.0.0.4", "key-a"), Stalled(port, "127.0.0.4")
        for upload_ in held + [over, keyless]:
            closes.opened.put(upload_)
        closes.done.set()
        closes.join(10)
        r = httpx.post(url + "/v1/jobs", files=upload(case_files), headers={"X-API-Key": "key-a"}, timeout=60)
    assert over.status == 429 and over.detail["code"] == "too_many_uploads" and over.held_s < 0.5
    assert keyless.status == 401 and keyless.held_s < 0.5
    assert [u.status for u in held] == [408, 408, 408] and all(0.9 < u.held_s < 2.0 for u in held), \
        [u.held_s for u in held]
    assert r.status_code == 202, r.text
    assert not any((tmp_path / "storage" / "incoming").iterdir())
