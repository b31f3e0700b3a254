"""Each mission key declared once: a dataclass field made by :func:`key` carries its YAML name,
default, unit, bounds, meaning and the source of its default. From that one declaration come

- the dataclass's default (the field's own),
- the parser (:func:`read_fields`: type, bounds, degrees → radians, unknown keys refused),
- ``fleetctl schema`` and the key tables of docs/mission-file.md (:func:`rows`, :func:`markdown`;
  tests/missionfile/test_mission_schema.py fails when the doc is not what the table says).

Keys whose parsing depends on other keys (the path's kind, the start's kind, lists of links,
partitions, vehicles, faults) keep their own readers in schema.py; their scalar keys are still
declared here.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, Field, dataclass, field, fields
from typing import Any

from .reader import Section

__all__ = ["Key", "key", "markdown", "read_fields", "rows"]


@dataclass(frozen=True)
class Key:
    """How one field appears in the mission file."""

    unit: str = "–"
    doc: str = ""
    source: str = "–"
    yaml: str | None = None  # the YAML name when it differs from the field's (angles: ``*_deg``)
    deg: bool = False  # YAML in degrees, the field in radians (bounds and doc default in degrees)
    choices: tuple[str, ...] = ()
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    optional: bool = False  # may be null (the default None)
    kind: str = ""  # float | int | bool | str; "" = from the default


def key(default: Any, *, unit: str = "–", doc: str = "", source: str = "–", yaml: str | None = None, deg: bool = False,
        choices: tuple[str, ...] = (), gt: float | None = None, ge: float | None = None, lt: float | None = None,
        le: float | None = None, kind: str = "") -> Any:
    """A dataclass field that is a mission key (``default`` in the field's unit: radians for angles)."""
    meta = Key(unit=unit, doc=doc, source=source, yaml=yaml, deg=deg, choices=choices, gt=gt, ge=ge, lt=lt, le=le,
               optional=default is None, kind=kind or _kind_of(default))
    return field(default=default, metadata={"key": meta})


def _kind_of(default: Any) -> str:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, str):
        return "str"
    return "float"  # a float, or None for an optional number


def _keys(cls: type) -> list[tuple[Field[Any], Key]]:
    return [(f, f.metadata["key"]) for f in fields(cls) if "key" in f.metadata]


def yaml_name(f: Field[Any], k: Key) -> str:
    return k.yaml or f.name


def read_fields(cls: type, s: Section, base: Any = None, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """Every key of ``cls`` read from ``s``: field name → value (absent keys: ``base``'s value,
    or the field's default). The caller builds the dataclass (and reads what is not a key)."""
    out: dict[str, Any] = {}
    for f, k in _keys(cls):
        if f.name in skip:
            continue
        name = yaml_name(f, k)
        default = getattr(base, f.name) if base is not None else (f.default if f.default is not MISSING else None)
        bounds = {b: getattr(k, b) for b in ("gt", "ge", "lt", "le") if getattr(k, b) is not None}
        if k.kind == "bool":
            v: Any = s.bool(name, default)
        elif k.kind == "int":
            v = s.int(name, default, ge=bounds.get("ge"), le=bounds.get("le")) if (s.has(name) or not k.optional) else _absent(s, name, default)
        elif k.kind == "str":
            if k.optional and not s.has(name):
                v = _absent(s, name, default)
            else:
                v = s.choice(name, k.choices, default) if k.choices else s.str(name, default)
        elif k.optional and not s.has(name):
            v = _absent(s, name, default)
        else:
            shown = math.degrees(default) if (k.deg and isinstance(default, float)) else default
            v = s.float(name, shown, **bounds)  # a number, in the file's unit
            if k.deg:
                v = math.radians(v)
        out[f.name] = v
    return out


def _absent(s: Section, name: str, default: Any) -> Any:
    """An optional key left out (or null): its default, the base's value (marked as read)."""
    s._seen.add(name)
    return default


def _show(v: Any, k: Key) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f"`{v}`"
    if k.deg:
        v = math.degrees(v)
    return f"{v:g}"


def _bounds(k: Key) -> str:
    parts = []
    if k.choices:
        return " \\| ".join(f"`{c}`" for c in k.choices)
    for op, sym in (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤")):
        v = getattr(k, op)
        if v is not None:
            parts.append(f"{sym} {v:g}")
    return ", ".join(parts) or "–"


def rows(cls: type, prefix: str = "") -> list[dict[str, str]]:
    """The keys of ``cls`` as rows: key, default, unit, bounds, meaning, source."""
    out = []
    for f, k in _keys(cls):
        out.append({
            "key": f"{prefix}{yaml_name(f, k)}",
            "default": _show(f.default, k),
            "unit": k.unit,
            "bounds": _bounds(k),
            "meaning": k.doc,
            "source": k.source,
        })
    return out


def markdown(cls: type, prefix: str = "") -> str:
    """The keys of ``cls`` as a Markdown table (docs/mission-file.md)."""
    lines = ["| key | default | unit | bounds | meaning | source of the default |", "|---|---|---|---|---|---|"]
    for r in rows(cls, prefix):
        lines.append(f"| `{r['key']}` | {r['default']} | {r['unit']} | {r['bounds']} | {r['meaning']} | {r['source']} |")
    return "\n".join(lines)


DOC_OPEN = "<!-- keys: {} (generated by `fleetctl schema --write-doc`; edit missionfile/schema.py) -->"
DOC_CLOSE = "<!-- /keys -->"


def sync_doc(text: str, sections: tuple[tuple[str, type], ...]) -> str:
    """``text`` (docs/mission-file.md) with every generated key table replaced by what the
    declarations say now. A table's place is marked by :data:`DOC_OPEN` … :data:`DOC_CLOSE`."""
    for name, cls in sections:
        opening = DOC_OPEN.format(name)
        i = text.find(opening)
        if i < 0:
            raise ValueError(f"docs/mission-file.md has no place for the keys of {name!r} ({opening})")
        j = text.index(DOC_CLOSE, i)
        prefix = name.split(".", 1)[1] + "." if "." in name else ""
        text = text[: i + len(opening)] + "\n\n" + markdown(cls, prefix) + "\n\n" + text[j:]
    return text
