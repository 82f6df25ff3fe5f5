"""Write a parsed TOML tree back as TOML (the dispersed vehicle file that load_vehicle and vamex-sim read).

Enough for our parameter and scenario files: tables, arrays of tables, numbers, booleans,
strings and (nested) lists; None (TOML has no null) is left out. The
standard library reads TOML but does not write it; one small writer beats a dependency.
"""
from __future__ import annotations

import json
import math


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)              # shortest round-trip form: the file reads back bit-identical
    if isinstance(v, str):
        return json.dumps(v)        # a TOML basic string: JSON's escapes are TOML's
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def dumps(tree: dict) -> str:
    """The TOML text of tree (a dict of dicts and values, as tomllib returns it)."""
    lines: list[str] = []

    def is_array_of_tables(v) -> bool:
        return isinstance(v, (list, tuple)) and bool(v) and all(isinstance(x, dict) for x in v)

    def body(node: dict, header: str | None, prefix: tuple[str, ...]):
        node = {k: v for k, v in node.items() if v is not None}      # TOML has no null: absent
        scalars = [(k, v) for k, v in node.items() if not isinstance(v, dict) and not is_array_of_tables(v)]
        tables = [(k, v) for k, v in node.items() if isinstance(v, dict)]
        arrays = [(k, v) for k, v in node.items() if is_array_of_tables(v)]
        if header and (scalars or not (tables or arrays)):
            lines.append(header)
        for k, v in scalars:
            lines.append(f"{_key(k)} = {_value(v)}")
        if scalars:
            lines.append("")
        for k, v in tables:
            p = prefix + (k,)
            body(v, f"[{'.'.join(_key(x) for x in p)}]", p)
        for k, items in arrays:
            p = prefix + (k,)
            for item in items:
                lines.append(f"[[{'.'.join(_key(x) for x in p)}]]")
                body(item, None, p)
                if not lines[-1] == "":
                    lines.append("")

    body(tree, None, ())
    return "\n".join(lines).rstrip() + "\n"
