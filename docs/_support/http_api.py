"""The HTTP API reference of `qlearn serve`, rendered from the app's own OpenAPI schema at build time.

`app.openapi()` of the FastAPI app (`qlearn.serve.app.create_app`) is generated from the very
pydantic models that check the requests, so the page lists what the server accepts: each path and
method, its summary, its path and query parameters, its request body's fields (type, default,
description) and its documented responses. Building the schema needs no server and no database
connection: `create_app` only records where the database is until the app starts.
"""

from __future__ import annotations

import html
import json

SKIPPED = ("/docs", "/redoc", "/openapi.json")  # FastAPI's own pages about the API
# Request bodies drawn in full under their endpoint; other models (inside a body) get a section.
REQUEST_MODELS_INLINE = ("ExperimentBody", "KeyBody", "BatchBody")


def schema() -> dict:
    """The OpenAPI document of the app `qlearn serve` runs."""
    from qlearn.serve.app import create_app

    return create_app("unused.sqlite").openapi()


def _resolve(node: dict, components: dict) -> dict:
    while "$ref" in node:
        node = components[node["$ref"].rsplit("/", 1)[-1]]
    return node


def _type(node: dict, components: dict) -> str:
    """A field's type in a few characters: string, number, array of string, object of number, ..."""
    if "$ref" in node:
        return node["$ref"].rsplit("/", 1)[-1]
    if "anyOf" in node:
        return " or ".join(_type(option, components) for option in node["anyOf"])
    kind = node.get("type", "any")
    if kind == "array":
        return f"array of {_type(node.get('items', {}), components)}"
    if kind == "object" and "additionalProperties" in node:
        return f"object of {_type(node['additionalProperties'], components)}"
    return kind


def _cell(text) -> str:
    return html.escape(str(text)).replace("|", "&#124;").replace("\n", " ")


def _fields_table(model: dict, components: dict) -> list[str]:
    """A Markdown table of a request body model's fields."""
    model = _resolve(model, components)
    required = set(model.get("required", ()))
    rows = ["| field | type | required | default | description |", "|---|---|---|---|---|"]
    for name, field in model.get("properties", {}).items():
        # pydantic leaves a default of None out of the schema: an optional field without one is null.
        default = "" if name in required else f"`{json.dumps(field.get('default'))}`"
        limits = [f"{key} {node[key]}" for node in (field, *field.get("anyOf", ()))
                  for key in ("minLength", "maxLength", "minItems", "maxItems") if key in node]
        description = " ".join(filter(None, [field.get("description", ""), ", ".join(limits) + "." if limits else ""]))
        rows.append(f"| `{name}` | {_cell(_type(field, components))} | {'yes' if name in required else 'no'} | "
                    f"{default} | {_cell(description)} |")
    return rows


def markdown(document: dict | None = None) -> str:
    """Markdown of every path and method of the schema (headings from level 2)."""
    document = document or schema()
    components = document.get("components", {}).get("schemas", {})
    out = []
    for path, methods in sorted(document["paths"].items()):
        if path in SKIPPED:
            continue
        for method, operation in methods.items():
            out += [f"## `{method.upper()} {path}`", "", operation.get("summary", ""), ""]
            if operation.get("tags"):
                out += [f"Group: {', '.join(operation['tags'])}.", ""]
            parameters = operation.get("parameters", [])
            if parameters:
                out += ["| parameter | in | type | required | default |", "|---|---|---|---|---|"]
                for p in parameters:
                    default = p.get("schema", {}).get("default", "")
                    out.append(f"| `{p['name']}` | {p['in']} | {_cell(_type(p.get('schema', {}), components))} | "
                               f"{'yes' if p.get('required') else 'no'} | {_cell(default)} |")
                out.append("")
            body = operation.get("requestBody")
            if body:
                content = body.get("content", {}).get("application/json", {})
                out += [f"Request body (JSON{', required' if body.get('required') else ''}):", ""]
                out += _fields_table(content.get("schema", {}), components) + [""]
            responses = [f"{status} {answer.get('description', '')}".strip()
                         for status, answer in operation.get("responses", {}).items()]
            out += [f"Responses: {'; '.join(responses)}.", ""]
    nested = [name for name in components if name not in REQUEST_MODELS_INLINE and not name.endswith("ValidationError")]
    if nested:
        out += ["## Models inside bodies", ""]
        for name in nested:
            out += [f"### `{name}`", "", components[name].get("description", ""), ""]
            out += _fields_table(components[name], components) + [""]
    return "\n".join(out)


def routes() -> list[tuple[str, str]]:
    """(METHOD, path) of every route of the app, FastAPI's own pages left out."""
    from qlearn.serve.app import create_app

    app = create_app("unused.sqlite")
    return sorted((method, route.path) for route in app.routes if getattr(route, "methods", None)
                  and route.path not in SKIPPED and not route.path.startswith("/docs")
                  for method in route.methods if method not in ("HEAD", "OPTIONS"))
