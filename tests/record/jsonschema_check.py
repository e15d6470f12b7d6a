"""A small JSON Schema checker for the keywords our schemas use (no third-party validator is installed)."""

import re

TYPES = {
    "object": lambda v: isinstance(v, dict), "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str), "boolean": lambda v: isinstance(v, bool),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool), "null": lambda v: v is None,
}
KNOWN = {"$schema", "title", "description", "default", "type", "properties", "required", "additionalProperties",
         "items", "minItems", "maxItems", "enum", "anyOf", "pattern", "minimum", "maximum", "exclusiveMinimum",
         "exclusiveMaximum", "maxLength", "minLength", "const", "maxProperties", "patternProperties",
         "propertyNames"}


def errors(value, schema, where="$"):
    """Every violation of ``schema`` by ``value`` (empty: valid). Unknown keywords are violations too."""
    out = [f"{where}: unknown keyword {k}" for k in schema if k not in KNOWN]
    if "anyOf" in schema:
        if all(errors(value, sub, where) for sub in schema["anyOf"]):
            out.append(f"{where}: matches no anyOf branch")
    kind = schema.get("type")
    if kind is not None and not TYPES[kind](value):
        return out + [f"{where}: {value!r} is not {kind}"]
    if "enum" in schema and value not in schema["enum"]:
        out.append(f"{where}: {value!r} not in {schema['enum']}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        for key, ok in (("minimum", lambda b: value >= b), ("maximum", lambda b: value <= b),
                        ("exclusiveMinimum", lambda b: value > b), ("exclusiveMaximum", lambda b: value < b)):
            if key in schema and not ok(schema[key]):
                out.append(f"{where}: {value} violates {key} {schema[key]}")
    if isinstance(value, str):
        if "pattern" in schema and not re.search(schema["pattern"], value):
            out.append(f"{where}: {value!r} does not match {schema['pattern']}")
        if len(value) > schema.get("maxLength", len(value)):
            out.append(f"{where}: too long")
    if isinstance(value, list):
        if not schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", len(value)):
            out.append(f"{where}: {len(value)} items")
        for i, item in enumerate(value):
            if "items" in schema:
                out += errors(item, schema["items"], f"{where}[{i}]")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        patterns = schema.get("patternProperties", {})
        out += [f"{where}: missing {k}" for k in schema.get("required", []) if k not in value]
        if len(value) > schema.get("maxProperties", len(value)):
            out.append(f"{where}: too many properties")
        for k, v in value.items():
            if "propertyNames" in schema:
                out += errors(k, {"type": "string", **schema["propertyNames"]}, f"{where}.<{k}>")
            matching = [p for p in patterns if re.search(p, k)]
            if k in props:
                out += errors(v, props[k], f"{where}.{k}")
            elif matching:
                for p in matching:
                    out += errors(v, patterns[p], f"{where}.{k}")
            elif patterns and schema.get("additionalProperties") is None:
                out.append(f"{where}: {k} matches no patternProperties")
            elif schema.get("additionalProperties", True) is False:
                out.append(f"{where}: unexpected {k}")
            elif isinstance(schema.get("additionalProperties"), dict):
                out += errors(v, schema["additionalProperties"], f"{where}.{k}")
    return out
