"""Checks the gateway's OpenAPI document with openapi-spec-validator, and the shipped example
requests against its TrajectoryRequest schema (jsonschema, draft 2020-12 as OpenAPI 3.1 uses).

    check_openapi.py OPENAPI_JSON EXAMPLE.json...

Each example must validate; each must fail once it carries an unknown field or loses its
`kind`, so the schema is neither empty nor open. Prints one line per example."""

import copy
import json
import sys

import jsonschema
from openapi_spec_validator import validate

doc = json.load(open(sys.argv[1]))
validate(doc)
print("openapi: the document passes openapi-spec-validator")
root = {"$ref": "#/components/schemas/TrajectoryRequest", "components": doc["components"]}
validator = jsonschema.Draft202012Validator(root)
failed = False
for path in sys.argv[2:]:
    example = json.load(open(path))
    errors = [e.message for e in validator.iter_errors(example)]
    extra = dict(example, colour="red")
    untagged = copy.deepcopy(example)
    untagged.pop("kind")
    if errors:
        print(f"openapi: {path}: INVALID: {errors[:3]}")
        failed = True
    elif validator.is_valid(extra) or validator.is_valid(untagged):
        print(f"openapi: {path}: the schema also admits it with an unknown field or no kind")
        failed = True
    else:
        print(f"openapi: {path}: valid (and invalid with an unknown field or without kind)")
sys.exit(1 if failed else 0)
