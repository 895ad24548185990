"""Property-based API test: schemathesis generates requests for every operation of the committed OpenAPI
document (openapi/openapi.json: a deployment with API keys), valid and invalid values, and sends them to a
real API (uvicorn, the session's real Redis) with keys, as one of its key holders.

Bounded and deterministic: a fixed seed, MAX_EXAMPLES per operation and generation mode, no example database;
the whole run takes about a minute. Zero failures are allowed in the enabled checks.
"""
import hypothesis
import pytest
import schemathesis
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (content_type_conformance, response_headers_conformance,
                                               response_schema_conformance, status_code_conformance)

from service.openapi import PATH
from service_helpers import serve

KEY = "key-schemathesis"
MAX_EXAMPLES = 100
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance,
          response_headers_conformance]

schema = schemathesis.openapi.from_path(PATH)


@pytest.fixture(scope="module")
def keyed_url(settings):
    with serve(settings.model_copy(update={"api_keys": [KEY]})) as url:
        yield url


@schema.parametrize()
@hypothesis.seed(20261215)
@hypothesis.settings(max_examples=MAX_EXAMPLES, deadline=None, database=None,
                     suppress_health_check=list(hypothesis.HealthCheck))
def test_api_conforms_to_its_openapi_document(case, keyed_url, one_worker):
    case.call_and_validate(base_url=keyed_url, headers={"X-API-Key": KEY}, checks=CHECKS, timeout=30)
