"""Property-based API test: schemathesis generates requests for every operation of the committed OpenAPI
document (openapi/openapi.json: a deployment with API keys), valid and invalid values, and sends them to a
real API (uvicorn, the session's real Redis) with keys, as one of its key holders.

Bounded and deterministic: a fixed seed, MAX_EXAMPLES per operation and generation mode, no example database;
the whole run takes about a minute. Zero failures are allowed in the enabled checks.

Schema-valid requests must be accepted (ST202, positive_data_acceptance), except on POST /v1/jobs: there the
document's oneOf says which fields go together, and a body it allows may still be refused for what its files
and options hold (random bytes are no mesh, and no schema can say which bytes are one), never for the fields
it gave (submissions_refused_only_for_their_contents).
"""
import re

import hypothesis
import pytest
import schemathesis
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (content_type_conformance, positive_data_acceptance,
                                               response_headers_conformance, response_schema_conformance,
                                               status_code_conformance)

from jobstore.inputs import FILE_FIELDS, input_kind
from service.openapi import PATH
from service.routes.jobs import SUBMIT_WAYS
from service.uploads import TEXT_FIELDS
from service_helpers import serve
from solver.errors import InputError

KEY = "key-schemathesis"
MAX_EXAMPLES = 100
SUBMIT = ("POST", "/v1/jobs")
# the refusals of a submission for the fields it gave (solver.io.inputs.input_kind, service.uploads), which the
# document's oneOf must rule out
FIELDS_REFUSED = re.compile(r"missing |, not both|give no |only with |unknown form field|given twice|"
                            r"must be a file upload")


@schemathesis.check
def positive_data_acceptance_elsewhere(ctx, response, case):
    """ST202 on every operation but POST /v1/jobs (see the module's doc)."""
    if (case.method, case.path) != SUBMIT:
        return positive_data_acceptance(ctx, response, case)
    return None


@schemathesis.check
def submissions_refused_only_for_their_contents(ctx, response, case):
    """A schema-valid body of POST /v1/jobs refused for the fields it gave: the oneOf and the server disagree."""
    positive = case.meta is not None and case.meta.generation.mode.is_positive
    if (case.method, case.path) != SUBMIT or not positive or response.status_code not in (400, 422):
        return None
    reason = response.json().get("detail", {}).get("reason", "")
    assert not FIELDS_REFUSED.search(reason), f"a documented way of submitting refused: {response.status_code} {reason}"
    return None


CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance,
          response_headers_conformance, positive_data_acceptance_elsewhere, submissions_refused_only_for_their_contents]

schema = schemathesis.openapi.from_path(PATH)


@pytest.fixture(scope="module")
def keyed_url(settings):
    with serve(settings.model_copy(update={"api_keys": [KEY]})) as url:
        yield url


def _kind(fields) -> str:
    """input_kind of a submission of ``fields`` (an example of a kind it cannot tell: 'any')."""
    return input_kind([f for f in fields if f in FILE_FIELDS], example="any" if "example" in fields else None,
                      options=[f for f in ("sequence",) if f in fields], from_job="from_job" in fields)


@pytest.mark.parametrize("way", SUBMIT_WAYS)
def test_each_documented_way_of_submitting_is_the_servers(way):
    """Each branch of the form's oneOf is a submission input_kind takes, and one it refuses with a required field
    left out or with any field the branch does not list (the solver's options go with every way)."""
    required, optional = SUBMIT_WAYS[way]
    given = required + optional
    assert _kind(given)
    for missing in required:
        with pytest.raises(InputError):
            _kind([f for f in given if f != missing])
    for extra in [f for f in FILE_FIELDS + TEXT_FIELDS if f not in given and f != "options"]:
        with pytest.raises(InputError):
            _kind([*given, extra])


@schema.parametrize()
@hypothesis.seed(20261215)
@hypothesis.settings(max_examples=MAX_EXAMPLES, deadline=None, database=None,
                     suppress_health_check=list(hypothesis.HealthCheck))
def test_api_conforms_to_its_openapi_document(case, keyed_url, one_worker):
    case.call_and_validate(base_url=keyed_url, headers={"X-API-Key": KEY}, checks=CHECKS, timeout=30)
