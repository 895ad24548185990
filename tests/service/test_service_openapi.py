"""openapi/openapi.json is the app's schema (regenerate with ``make openapi``)."""
import json

from service.app import create_app
from service.openapi import PATH, document
from jobstore.settings import Settings


def test_committed_openapi_matches_the_app():
    assert PATH.exists(), "openapi/openapi.json is missing: run make openapi"
    assert json.loads(PATH.read_text()) == create_app(Settings(api_keys=["k"])).openapi(), "run make openapi"
    assert PATH.read_text() == document()


def test_security_is_declared_only_when_keys_are_on():
    """With keys every /v1 operation names the key schemes; without keys none does (nothing asks for one)."""
    keyed, open_ = create_app(Settings(api_keys=["k"])).openapi(), create_app(Settings()).openapi()
    v1 = [(path, method) for path, ops in keyed["paths"].items() if path.startswith("/v1") for method in ops]
    assert v1 and all(keyed["paths"][p][m].get("security") for p, m in v1)
    assert "securitySchemes" in keyed["components"]
    assert not any("security" in op for ops in open_["paths"].values() for op in ops.values())
    assert "securitySchemes" not in open_.get("components", {})
    assert {p: set(ops) for p, ops in open_["paths"].items()} == {p: set(ops) for p, ops in keyed["paths"].items()}


def test_openapi_documents_the_upload_form_and_errors():
    doc = create_app(Settings()).openapi()
    post = doc["paths"]["/v1/jobs"]["post"]
    form = post["requestBody"]["content"]["multipart/form-data"]["schema"]["properties"]
    assert {"source_rest", "source_pose", "target_rest", "segmentation", "example", "options"} <= set(form)
    assert post["responses"]["422"]["content"]["application/json"]["schema"]["$ref"].endswith("/ErrorResponse")
    assert {"/v1/jobs/{job_id}/events", "/v1/jobs/{job_id}/energy", "/v1/jobs/{job_id}/result.{fmt}",
            "/healthz", "/readyz", "/v1/examples"} <= set(doc["paths"])
