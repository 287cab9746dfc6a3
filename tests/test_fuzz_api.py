"""The whole REST API fuzzed from its own OpenAPI schema (schemathesis) against the app
served on 127.0.0.1 with a real worker on the simulator, as an operator (with the token):
no 5xx, and every response — status code, headers, body — matches the schema. Bounded:
a few examples per operation, so it fits in `make test`."""

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import positive_data_acceptance
from test_access import AUTH, served_app

EXAMPLES_PER_OPERATION = 12
LOOSER_THAN_CODE = positive_data_acceptance
"""Not checked: that every schema-valid request is accepted. The schema cannot say which
gains a controller type takes nor their ranges (checked by the registry: 422 naming the
gain), nor what the lab's state allows (409)."""


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    with served_app(tmp_path_factory.mktemp("fuzz")) as (base_url, _app):
        yield base_url, schemathesis.openapi.from_url(f"{base_url}/openapi.json")


def test_the_api_answers_every_generated_request_as_its_schema_says(api):
    base_url, schema = api
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 20
    failures = {}
    for operation in operations:

        @settings(
            max_examples=EXAMPLES_PER_OPERATION,
            deadline=None,
            suppress_health_check=list(HealthCheck),
            database=None,
        )
        @given(case=operation.as_strategy())
        def fuzz(case):
            case.call_and_validate(
                base_url=base_url, headers=AUTH, timeout=30, excluded_checks=[LOOSER_THAN_CODE]
            )

        try:
            fuzz()
        except Exception as exc:
            failures[operation.label] = str(exc)[:1500]
    assert not failures, "\n\n".join(f"{label}:\n{text}" for label, text in failures.items())
