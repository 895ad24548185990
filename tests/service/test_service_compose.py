"""docker-compose.yml parses and wires Redis, the API and a scalable worker to one storage volume, or (profile
``s3``) to the SeaweedFS service's bucket.

No Docker engine runs the tests, so this checks what ``docker compose config`` would reject and what
``--scale worker=N`` needs (no container_name, no fixed host port on the worker).
"""
import yaml

from service_helpers import REPO

SERVICE_KEYS = {"image", "build", "command", "environment", "ports", "volumes", "depends_on", "healthcheck",
                "restart", "stop_grace_period", "profiles"}


def test_compose_file():
    doc = yaml.safe_load((REPO / "docker-compose.yml").read_text())
    services = doc["services"]
    assert set(services) == {"redis", "api", "worker", "seaweedfs"}
    for name, service in services.items():
        assert set(service) <= SERVICE_KEYS, (name, set(service) - SERVICE_KEYS)
        assert "image" in service or "build" in service
    worker, api = services["worker"], services["api"]
    assert "container_name" not in worker and "ports" not in worker
    assert worker["command"] == ["python", "-m", "worker"]
    assert worker["image"] == api["image"] and api["build"] == "."
    assert "storage:/data" in worker["volumes"] and "storage:/data" in api["volumes"]
    assert set(doc["volumes"]) == {"storage", "redis-data", "objects"}
    store = services["seaweedfs"]
    assert store["profiles"] == ["s3"] and "-s3.port=8333" in store["command"] and "ports" not in store
    assert api["depends_on"]["seaweedfs"]["required"] is False  # the default compose has no seaweedfs
    for service in (api, worker):
        env = service["environment"]
        assert env["SHAPE_TRANSFER_REDIS_URL"] == "redis://redis:6379/0" and env["SHAPE_TRANSFER_STORAGE_DIR"] == "/data"
        assert env["SHAPE_TRANSFER_STORAGE"] == "${SHAPE_TRANSFER_STORAGE:-local}"  # local unless asked
        assert env["SHAPE_TRANSFER_S3_ENDPOINT_URL"] == "${SHAPE_TRANSFER_S3_ENDPOINT_URL:-http://seaweedfs:8333}"
        assert env["SHAPE_TRANSFER_S3_ACCESS_KEY_ID"] == store["environment"]["AWS_ACCESS_KEY_ID"]
    assert (REPO / "Dockerfile").exists()

