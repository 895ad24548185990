"""With API keys set, every /v1 request needs one and a key sees only its own jobs."""
import httpx
import pytest

from service_helpers import EXAMPLE, serve, wait_status


@pytest.fixture(scope="module")
def keyed_url(settings):
    with serve(settings.model_copy(update={"api_keys": ["key-alice", "key-bob"]})) as url:
        yield url


def test_keys_are_required_and_jobs_are_private(keyed_url, one_worker):
    anonymous = httpx.Client(base_url=keyed_url)
    alice = httpx.Client(base_url=keyed_url, headers={"X-API-Key": "key-alice"})
    bob = httpx.Client(base_url=keyed_url, headers={"Authorization": "Bearer key-bob"})

    for path in ("/v1/jobs", "/v1/examples"):
        r = anonymous.get(path)
        assert r.status_code == 401 and r.json()["detail"]["code"] == "unauthorized"
    assert httpx.get(f"{keyed_url}/v1/jobs", headers={"X-API-Key": "wrong"}).status_code == 401
    assert anonymous.post("/v1/jobs", data={"example": EXAMPLE}).status_code == 401
    assert anonymous.get("/healthz").status_code == 200  # probes stay open

    r = alice.post("/v1/jobs", data={"example": EXAMPLE, "options": '{"max_iterations": 1}'})
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    assert wait_status(alice, job_id, {"finished"})["status"] == "finished"
    assert alice.get(f"/v1/jobs/{job_id}/result.glb").status_code == 200
    assert [j["id"] for j in alice.get("/v1/jobs").json()["jobs"]] == [job_id]

    for path in ("", "/result.glb", "/energy", "/events"):
        assert bob.get(f"/v1/jobs/{job_id}{path}").status_code == 404
    assert bob.delete(f"/v1/jobs/{job_id}").status_code == 404
    assert bob.get("/v1/jobs").json()["jobs"] == []
