"""schemathesis against the Avatar's own OpenAPI schema, over a real uvicorn on loopback: a
bounded, derandomized number of cases per operation (valid and invalid input), and for each
answer: no 5xx, a status the schema declares, a body and content type that match it."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from protocol.settings import Settings
from tests.server.conftest import Avatar, run_avatar

EXAMPLES_PER_OPERATION = 25
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_schema_conformance]


@pytest.fixture(scope="module")
def fuzzed(virtual_settings: Settings) -> Iterator[Avatar]:
    with run_avatar(virtual_settings.model_copy(update={"avatar": virtual_settings.avatar
                                                        .model_copy(update={"realtime": False})
                                                        })) as url:
        yield url


def homogeneous_tuples(node: Any) -> Any:
    """The schema with each tuple of one item type (``prefixItems`` all alike, as pydantic
    writes ``tuple[float, float]``) spelled as an array of that type with a fixed length, which
    means the same. schemathesis 4.32 rewrites ``prefixItems`` into Draft 4's ``items: [...]``
    and then validates responses with a Draft 2020-12 validator that refuses it ("Invalid
    Schema Object in response definition"): a bug of the tool, not of the server."""
    if isinstance(node, list):
        return [homogeneous_tuples(x) for x in node]
    if not isinstance(node, dict):
        return node
    out = {k: homogeneous_tuples(v) for k, v in node.items()}
    prefix = out.get("prefixItems")
    if isinstance(prefix, list) and prefix and "items" not in out \
            and all(p == prefix[0] for p in prefix):
        del out["prefixItems"]
        out.update(items=prefix[0], minItems=len(prefix), maxItems=len(prefix))
    return out


def fuzz(strategy: Any, label: str, base_url: str, counts: dict[str, int],
         failures: list[str]) -> None:
    @settings(max_examples=EXAMPLES_PER_OPERATION, derandomize=True, deadline=None,
              database=None, suppress_health_check=list(HealthCheck))
    @given(strategy)
    def run(case: Any) -> None:
        counts[label] += 1
        response = case.call(base_url=base_url, timeout=20)
        try:
            case.validate_response(response, checks=CHECKS)
        except Exception as err:  # collect them all, then fail once
            failures.append(f"{label}: {err}")

    try:
        run()
    except Unsatisfiable:  # invalid input asked of an operation that takes none
        pass


@pytest.mark.slow
@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE],
                         ids=["valid", "invalid"])
def test_no_5xx_and_every_answer_matches_the_schema(fuzzed: Avatar, mode: GenerationMode,
                                                    record_property: Any) -> None:
    schema = schemathesis.openapi.from_dict(
        homogeneous_tuples(httpx.get(fuzzed + "/openapi.json").json()))
    counts: dict[str, int] = {}
    failures: list[str] = []
    for result in schema.get_all_operations():
        operation = result.ok()
        label = f"{operation.method.upper()} {operation.path}"
        counts[label] = 0

        fuzz(operation.as_strategy(generation_mode=mode), label, fuzzed, counts, failures)
        # the fuzzing may have engaged the emergency stop: release it for the next operation
        httpx.delete(fuzzed + "/v1/stop")
    total = sum(counts.values())
    record_property("fuzzed_cases", total)
    print(f"\nschemathesis ({mode.value}): {total} cases over {len(counts)} operations",
          file=sys.stderr)
    assert not failures, "\n\n".join(failures[:10])
    assert httpx.get(fuzzed + "/v1/health").status_code == 200
