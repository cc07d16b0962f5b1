"""The JSON Schema (draft 2020-12) of the certificate file, shipped as ``verify/certificate.schema.json``.

Stdlib and jsonschema only, so that :mod:`verify.check` can use it without CasADi or cvxpy.
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from typing import Any

import jsonschema

__all__ = ["load_schema", "schema_errors", "validate_certificate"]


@functools.cache
def load_schema() -> dict[str, Any]:
    """The certificate schema as a dict (checked against the draft 2020-12 meta-schema once)."""
    text = resources.files("verify").joinpath("certificate.schema.json").read_text(encoding="utf-8")
    schema = json.loads(text)
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


def schema_errors(doc: Any) -> list[str]:
    """One line per violation of the schema, each naming the path in the document; empty when valid."""
    validator = jsonschema.Draft202012Validator(load_schema())
    out = []
    for err in sorted(validator.iter_errors(doc), key=lambda e: list(map(str, e.absolute_path))):
        path = "/".join(str(p) for p in err.absolute_path) or "(top level)"
        message = err.message if len(err.message) <= 200 else err.message[:197] + "..."
        out.append(f"schema: {path}: {message}")
    return out


def validate_certificate(doc: Any) -> None:
    """Raise ``ValueError`` with the first violation when ``doc`` does not follow the schema."""
    errors = schema_errors(doc)
    if errors:
        raise ValueError(errors[0] + (f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""))
