"""A small strict reader for nested YAML mappings.

Every error names the file, the dotted key path and what is wrong, in one line:
``configs/x.yaml: swarm.eta_m: must be > 0, got -1``. Unknown keys are errors (typos must not
pass silently). This is the only validation machinery in the project; the mission schema in
:mod:`missionfile.schema` is written with it.
"""

from __future__ import annotations

import builtins
import math
from collections.abc import Iterable, Sequence
from typing import Any

import yaml

from .errors import BadInput

# Bounds of what a mission file may be at all, before its keys are read. A mission is a few
# hundred lines: these are far above any real one and far below what exhausts memory or the
# interpreter's stack (YAML's composer recurses per level: ~300 levels hit Python's limit).
MAX_FILE_BYTES = 1 << 20  # 1 MiB
MAX_DEPTH = 24  # nested mappings/lists
MAX_ALIASES = 64  # *alias uses: an alias bomb multiplies nodes by reusing anchors
MAX_NODES = 200_000  # scalars + collections, aliases counted with what they point to
MAX_INT_DIGITS = 30  # longer integers are kept as OversizedNumber (Python refuses > 4300 digits)


class ConfigError(BadInput):
    """Bad input in a mission file. ``str(err)`` is the one-line message for the user."""

    def __init__(self, file: str, key: str, what: str) -> None:
        self.file, self.key, self.what = file, _one_line(key, 120), _one_line(what, 400)
        where = f"{file}: {self.key}: " if key else f"{file}: "
        super().__init__(where + self.what)


def _one_line(text: str, limit: int) -> str:
    """``text`` as one line of at most ``limit`` characters (a key may hold anything)."""
    text = str(text).replace("\r", "\\r").replace("\n", "\\n")
    return text if len(text) <= limit else text[: limit - 3] + "..."


_MISSING = object()


class OversizedNumber(str):
    """An integer literal too long to be any setting (kept as its text, never converted)."""

    def describe(self) -> str:
        return f"a {len(self.lstrip('+-').replace('_', ''))}-digit number"


class _SafeLoader(yaml.SafeLoader):
    """yaml.SafeLoader with the bounds above: duplicate keys refused, aliases, depth and node
    count bounded, huge integers not converted. Raises yaml.YAMLError subclasses (with marks)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0
        self._nodes = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise yaml.composer.ComposerError(None, None, f"more than {MAX_ALIASES} aliases (*name)", self.peek_event().start_mark)
        self._nodes += 1
        if self._nodes > MAX_NODES:
            raise yaml.composer.ComposerError(None, None, f"more than {MAX_NODES} values", self.peek_event().start_mark)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise yaml.composer.ComposerError(None, None, f"nested deeper than {MAX_DEPTH} levels", self.peek_event().start_mark)
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        return node

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            self.flatten_mapping(node)
            seen: dict[Any, Any] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    if key in seen:
                        raise yaml.constructor.ConstructorError(
                            None, None, f"duplicate key {_trim(repr(key))} (first at line {seen[key].line + 1})", key_node.start_mark
                        )
                    seen[key] = key_node.start_mark
                except TypeError:
                    pass  # unhashable: the base class says so with its own message
        return super().construct_mapping(node, deep)

    def construct_yaml_int(self, node: Any) -> Any:
        digits = str(node.value).lstrip("+-").replace("_", "")
        if len(digits) > MAX_INT_DIGITS:
            return OversizedNumber(node.value)
        return super().construct_yaml_int(node)


_SafeLoader.add_constructor("tag:yaml.org,2002:int", _SafeLoader.construct_yaml_int)


def _expanded_size(node: Any, limit: int) -> int:
    """Nodes of a composed tree counting every alias's subtree again (stops at ``limit``)."""
    total, stack = 0, [node]
    while stack and total <= limit:
        n = stack.pop()
        total += 1
        if isinstance(n, yaml.SequenceNode):
            stack.extend(n.value)
        elif isinstance(n, yaml.MappingNode):
            for k, v in n.value:
                stack.extend((k, v))
    return total


def load_yaml(text: str, file: str) -> Any:
    """Parse a mission's YAML text within the bounds above; ConfigError naming the file and
    the line otherwise."""
    if len(text.encode("utf-8", errors="replace")) > MAX_FILE_BYTES:
        raise ConfigError(file, "", f"larger than {MAX_FILE_BYTES // 1024} KiB: not a mission file")
    loader = None
    try:
        loader = _SafeLoader(text)  # its reader refuses unprintable characters (a NUL byte) here already
        node = loader.get_single_node()
        if node is not None and _expanded_size(node, MAX_NODES) > MAX_NODES:
            raise ConfigError(file, "", f"unreadable YAML: more than {MAX_NODES} values once aliases are expanded")
        return None if node is None else loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(file, "", f"unreadable YAML: {where}{problem}") from None
    except ConfigError:
        raise
    except (ValueError, OverflowError, RecursionError, MemoryError) as exc:
        # the constructors' own conversions (a timestamp out of range, ...): still one line
        raise ConfigError(file, "", f"unreadable YAML: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None
    finally:
        if loader is not None:
            loader.dispose()


class Section:
    """A view on one mapping of the YAML document, tracking which keys were read.

    Call :meth:`done` after reading every key: any key left over is reported as unknown.
    """

    def __init__(self, raw: Any, path: builtins.str, file: builtins.str) -> None:
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            raise ConfigError(file, path or "(top level)", f"must be a mapping, got {_kind(raw)}")
        for k in raw:
            if not isinstance(k, builtins.str):
                raise ConfigError(file, path or "(top level)", f"keys must be strings, got {_show(k)}")
        self.raw: dict[str, Any] = raw
        self.path = path
        self.file = file
        self._seen: set[str] = set()

    # -- plumbing ---------------------------------------------------------------------------
    def key(self, name: builtins.str) -> builtins.str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: builtins.str, what: builtins.str) -> ConfigError:
        return ConfigError(self.file, self.key(name), what)

    def has(self, name: builtins.str) -> bool:
        return name in self.raw and self.raw[name] is not None

    def _get(self, name: builtins.str, default: Any) -> Any:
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
        name: builtins.str,
        default: Any = _MISSING,
        *,
        gt: builtins.float | None = None,
        ge: builtins.float | None = None,
        lt: builtins.float | None = None,
        le: builtins.float | None = None,
    ) -> Any:
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return value
        return _check_number(self, name, value, gt=gt, ge=ge, lt=lt, le=le)

    def optional_float(self, name: builtins.str, **bounds: builtins.float) -> builtins.float | None:
        if not self.has(name):
            self._seen.add(name)
            return None
        return self.float(name, **bounds)

    def int(self, name: builtins.str, default: Any = _MISSING, *, ge: builtins.int | None = None, le: builtins.int | None = None) -> Any:
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return value
        if isinstance(value, bool) or not isinstance(value, builtins.int):
            raise self.error(name, f"must be an integer, got {_show(value)}")
        if ge is not None and value < ge:
            raise self.error(name, f"must be >= {ge}, got {value}")
        if le is not None and value > le:
            raise self.error(name, f"must be <= {le}, got {value}")
        return value

    def bool(self, name: builtins.str, default: Any = _MISSING) -> Any:
        value = self._get(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, got {_show(value)}")
        return value

    def str(self, name: builtins.str, default: Any = _MISSING) -> Any:
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return value
        if not isinstance(value, builtins.str) or not value:
            raise self.error(name, f"must be a non-empty string, got {_show(value)}")
        return value

    def choice(self, name: builtins.str, options: Sequence[builtins.str], default: Any = _MISSING) -> builtins.str:
        value = self.str(name, default)
        if value not in options:
            raise self.error(name, f"must be one of {', '.join(options)}; got {_show(value)}")
        return value

    def floats(
        self,
        name: builtins.str,
        default: Any = _MISSING,
        *,
        length: builtins.int | None = None,
        min_len: builtins.int = 0,
        max_len: builtins.int | None = None,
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

    def points(self, name: builtins.str, default: Any = _MISSING, *, min_len: builtins.int = 1) -> Any:
        """A list of [x, y] pairs."""
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return value
        if not isinstance(value, list) or len(value) < min_len:
            raise self.error(name, f"must be a list of at least {min_len} [x, y] pairs")
        out = []
        for i, p in enumerate(value):
            if not isinstance(p, list) or len(p) != 2:
                raise self.error(f"{name}[{i}]", f"must be an [x, y] pair, got {_show(p)}")
            out.append((_check_number(self, f"{name}[{i}][0]", p[0]), _check_number(self, f"{name}[{i}][1]", p[1])))
        return tuple(out)

    def sub(self, name: builtins.str) -> Section:
        self._seen.add(name)
        return Section(self.raw.get(name), self.key(name), self.file)

    def list(self, name: builtins.str) -> list[Any]:
        value = self._get(name, [])
        if not isinstance(value, list):
            raise self.error(name, f"must be a list, got {_kind(value)}")
        return value

    def item(self, name: builtins.str, index: builtins.int, raw: Any) -> Section:
        return Section(raw, f"{self.key(name)}[{index}]", self.file)


def _check_number(
    sec: Section,
    name: builtins.str,
    value: Any,
    *,
    gt: builtins.float | None = None,
    ge: builtins.float | None = None,
    lt: builtins.float | None = None,
    le: builtins.float | None = None,
) -> builtins.float:
    if isinstance(value, bool) or not isinstance(value, (int, builtins.float)):
        hint = ""
        if isinstance(value, builtins.str) and not isinstance(value, OversizedNumber):
            try:
                float(value)
                bare = value.strip().lower()
                exponent = "e" in bare and bare.rsplit("e", 1)[1][:1].isdigit()
                hint = " (YAML 1.1 reads 1.0e12 as text: write 1.0e+12)" if exponent else " (a quoted number is text: drop the quotes)"
            except ValueError:
                pass
        raise sec.error(name, f"must be a number, got {_show(value)}{hint}")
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


def _trim(text: builtins.str, limit: builtins.int = 40) -> builtins.str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _show(value: Any) -> builtins.str:
    """What a wrong value is, for a one-line message: its kind and (at most 40 characters of) it."""
    if isinstance(value, OversizedNumber):
        return value.describe()
    return f"{_kind(value)} {_trim(repr(value))}"


def _kind(value: Any) -> builtins.str:
    if isinstance(value, OversizedNumber):
        return value.describe()
    return {dict: "a mapping", list: "a list", builtins.str: "a string", bool: "a boolean"}.get(
        type(value), type(value).__name__
    )


def _hint(name: builtins.str, known: Iterable[str]) -> builtins.str:
    import difflib

    close = difflib.get_close_matches(name, list(known), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""
