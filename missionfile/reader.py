"""A small strict reader for nested YAML mappings.

Every error names the file, the dotted key path and what is wrong, in one line:
``configs/x.yaml: swarm.eta_m: must be > 0, got -1``. Unknown keys are errors (typos must not
pass silently). This is the only validation machinery in the project; the mission schema in
:mod:`missionfile.schema` is written with it.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence


class ConfigError(ValueError):
    """Bad input in a mission file. ``str(err)`` is the one-line message for the user."""

    def __init__(self, file: str, key: str, what: str) -> None:
        self.file, self.key, self.what = file, key, what
        where = f"{file}: {key}: " if key else f"{file}: "
        super().__init__(where + what)


_MISSING = object()


class Section:
    """A view on one mapping of the YAML document, tracking which keys were read.

    Call :meth:`done` after reading every key: any key left over is reported as unknown.
    """

    def __init__(self, raw: Any, path: str, file: str) -> None:
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            raise ConfigError(file, path or "(top level)", f"must be a mapping, got {_kind(raw)}")
        for k in raw:
            if not isinstance(k, str):
                raise ConfigError(file, path or "(top level)", f"keys must be strings, got {k!r}")
        self.raw: dict[str, Any] = raw
        self.path = path
        self.file = file
        self._seen: set[str] = set()

    # -- plumbing ---------------------------------------------------------------------------
    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, what: str) -> ConfigError:
        return ConfigError(self.file, self.key(name), what)

    def has(self, name: str) -> bool:
        return name in self.raw and self.raw[name] is not None

    def _get(self, name: str, default: Any) -> Any:
        self._seen.add(name)
        value = self.raw.get(name, _MISSING)
        if value is _MISSING or value is None:
            if default is _MISSING:
                raise self.error(name, "is required")
            return default
        return value

    def done(self) -> None:
        unknown = [k for k in self.raw if k not in self._seen]
        if unknown:
            raise self.error(unknown[0], "unknown key" + _hint(unknown[0], self._seen))

    # -- typed getters -----------------------------------------------------------------------
    def float(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
    ) -> Any:
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return value
        return _check_number(self, name, value, gt=gt, ge=ge, lt=lt, le=le)

    def optional_float(self, name: str, **bounds: float) -> float | None:
        if not self.has(name):
            self._seen.add(name)
            return None
        return self.float(name, **bounds)

    def int(self, name: str, default: Any = _MISSING, *, ge: int | None = None, le: int | None = None) -> Any:
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"must be an integer, got {_kind(value)} {value!r}")
        if ge is not None and value < ge:
            raise self.error(name, f"must be >= {ge}, got {value}")
        if le is not None and value > le:
            raise self.error(name, f"must be <= {le}, got {value}")
        return value

    def bool(self, name: str, default: Any = _MISSING) -> Any:
        value = self._get(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, got {value!r}")
        return value

    def str(self, name: str, default: Any = _MISSING) -> Any:
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return value
        if not isinstance(value, str) or not value:
            raise self.error(name, f"must be a non-empty string, got {_kind(value)} {value!r}")
        return value

    def choice(self, name: str, options: Sequence[str], default: Any = _MISSING) -> str:
        value = self.str(name, default)
        if value not in options:
            raise self.error(name, f"must be one of {', '.join(options)}; got {value!r}")
        return value

    def floats(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        length: int | None = None,
        min_len: int = 0,
        max_len: int | None = None,
    ) -> Any:
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return value
        if not isinstance(value, list):
            raise self.error(name, f"must be a list of numbers, got {_kind(value)}")
        if length is not None and len(value) != length:
            raise self.error(name, f"must have {length} numbers, got {len(value)}")
        if len(value) < min_len:
            raise self.error(name, f"must have at least {min_len} numbers, got {len(value)}")
        if max_len is not None and len(value) > max_len:
            raise self.error(name, f"must have at most {max_len} numbers, got {len(value)}")
        return tuple(_check_number(self, f"{name}[{i}]", v) for i, v in enumerate(value))

    def points(self, name: str, default: Any = _MISSING, *, min_len: int = 1) -> Any:
        """A list of [x, y] pairs."""
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return value
        if not isinstance(value, list) or len(value) < min_len:
            raise self.error(name, f"must be a list of at least {min_len} [x, y] pairs")
        out = []
        for i, p in enumerate(value):
            if not isinstance(p, list) or len(p) != 2:
                raise self.error(f"{name}[{i}]", f"must be an [x, y] pair, got {p!r}")
            out.append((_check_number(self, f"{name}[{i}][0]", p[0]), _check_number(self, f"{name}[{i}][1]", p[1])))
        return tuple(out)

    def sub(self, name: str) -> "Section":
        self._seen.add(name)
        return Section(self.raw.get(name), self.key(name), self.file)

    def list(self, name: str) -> list[Any]:
        value = self._get(name, [])
        if not isinstance(value, list):
            raise self.error(name, f"must be a list, got {_kind(value)}")
        return value

    def item(self, name: str, index: int, raw: Any) -> "Section":
        return Section(raw, f"{self.key(name)}[{index}]", self.file)


def _check_number(
    sec: Section,
    name: str,
    value: Any,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise sec.error(name, f"must be a number, got {_kind(value)} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise sec.error(name, f"must be finite, got {value!r}")
    if gt is not None and not v > gt:
        raise sec.error(name, f"must be > {gt:g}, got {v:g}")
    if ge is not None and not v >= ge:
        raise sec.error(name, f"must be >= {ge:g}, got {v:g}")
    if lt is not None and not v < lt:
        raise sec.error(name, f"must be < {lt:g}, got {v:g}")
    if le is not None and not v <= le:
        raise sec.error(name, f"must be <= {le:g}, got {v:g}")
    return v


def _kind(value: Any) -> str:
    return {dict: "a mapping", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), type(value).__name__
    )


def _hint(name: str, known: Iterable[str]) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(known), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""
