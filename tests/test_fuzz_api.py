"""The whole REST API fuzzed from its own OpenAPI schema (schemathesis) against the app
served on 127.0.0.1 with a real worker on the simulator, as an operator (with the token):
no 5xx, and every response — status code, headers, body — matches the schema. Bounded:
a few examples per operation, so it fits in `make test`."""

import os

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import positive_data_acceptance
from test_access import AUTH, served_app

EXAMPLES_PER_OPERATION = 12
EXPENSIVE = (
    "/api/design",
    "/api/analysis",
    "/api/identifications",
    "/api/import",
    "/api/commissioning",
    "/api/twin",
)
EXAMPLES_PER_EXPENSIVE_OPERATION = 3
"""Operations that compute (designs, fits) or start experiments: fewer examples."""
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
    only = os.environ.get("FLEXLAB_FUZZ_ONLY")
    if only:  # one operation, to reproduce a failure: FLEXLAB_FUZZ_ONLY="POST /api/runs"
        operations = [op for op in operations if op.label == only]
    assert len(operations) >= (1 if os.environ.get("FLEXLAB_FUZZ_ONLY") else 20)
    failures = {}
    for operation in operations:
        expensive = operation.path.startswith(EXPENSIVE)

        @settings(
            max_examples=EXAMPLES_PER_EXPENSIVE_OPERATION if expensive else EXAMPLES_PER_OPERATION,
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
            parts = [exc, *getattr(exc, "exceptions", ())]
            failures[operation.label] = "\n".join(str(part)[:1500] for part in parts)
    assert not failures, "\n\n".join(f"{label}:\n{text}" for label, text in failures.items())
