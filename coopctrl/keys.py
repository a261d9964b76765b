"""The machinery of typed scenario tables: each key is defined once, with its kind, unit,
default and check side by side, and the same definition parses, checks, prints and
describes it (JSON Schema, the README's key table).

A table is a frozen dataclass deriving from :class:`Table` whose fields are made by
:func:`key` (a value), :func:`table` (a sub-table) or :func:`tables` (a list of
sub-tables)::

    @dataclass(frozen=True, kw_only=True)
    class Gains(Table):
        K_db: float = key(POSITIVE, unit="1/s", doc="eq 7")

Constructing a table checks every value (``Gains(K_db=-1)`` raises
:class:`~coopctrl.errors.ScenarioValueError` naming ``K_db``); :meth:`Table.from_dict`
also refuses keys the table does not take. Every number must be finite and either 0 or
of a magnitude within [:data:`TINY`, :data:`HUGE`]: the control laws multiply up to about
six of them (eq 37's ellipsoid), and the product must stay finite in double precision.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import InitVar, dataclass
from typing import Any, ClassVar

from .errors import MissingKeyError, ScenarioValueError, UnknownKeyError

HUGE = 1e30  # largest magnitude of a scenario number
TINY = 1e-30  # smallest magnitude of a non-zero scenario number


class _Required:
    """The default of a key that has none: leaving it out is an error."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


class Kind:
    """How the values of one key are parsed, checked, written out and described."""

    expected: str = "a value"

    def parse(self, value: Any, key: str) -> Any:
        """The typed value of ``value`` (from TOML, an override or Python), or an error."""
        raise NotImplementedError

    def plain(self, value: Any) -> Any:
        """The typed value as TOML/JSON data (tuples become lists)."""
        return value

    def schema(self) -> dict[str, Any]:
        """A JSON Schema fragment for the values."""
        raise NotImplementedError


@dataclass(frozen=True)
class Number(Kind):
    """A finite number, at least ``minimum`` (or above it when ``exclusive``)."""

    minimum: float | None = None
    exclusive: bool = False
    integer: bool = False

    @property
    def expected(self) -> str:
        what = "a whole number" if self.integer else "a finite number"
        if self.minimum is None:
            return what
        return f"{what} {'>' if self.exclusive else '>='} {self.minimum:g}"

    def parse(self, value: Any, key: str) -> float | int:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioValueError(key, value, self.expected)
        # A TOML integer may be beyond any float: compare it before converting it.
        if not (abs(value) <= HUGE if isinstance(value, int) else math.isfinite(value)):
            if isinstance(value, float):
                raise ScenarioValueError(key, value, self.expected)
        elif self.minimum is not None and (
            value < self.minimum or (self.exclusive and value == self.minimum)
        ):
            raise ScenarioValueError(key, value, self.expected)
        if value != 0 and not TINY <= abs(value) <= HUGE:
            zero = ", or 0" if self.allows_zero() else ""
            raise ScenarioValueError(
                key,
                value,
                f"{self.expected} of magnitude between 1e-30 and 1e30{zero}",
                " (the laws' products of such values overflow double precision)",
            )
        if self.integer:
            if value != int(value):
                raise ScenarioValueError(key, value, self.expected)
            return int(value)
        return float(value)

    def allows_zero(self) -> bool:
        """Whether 0 is an allowed value."""
        if self.minimum is None:
            return True
        return self.minimum < 0 or (self.minimum == 0 and not self.exclusive)

    def schema(self) -> dict[str, Any]:
        schema: dict[str, Any] = {"type": "integer" if self.integer else "number"}
        if self.minimum is not None:
            schema["exclusiveMinimum" if self.exclusive else "minimum"] = self.minimum
        schema["maximum"] = HUGE
        if self.minimum is None:
            schema["minimum"] = -HUGE
        return schema


FINITE = Number()
POSITIVE = Number(0.0, exclusive=True)
NONNEGATIVE = Number(0.0)


@dataclass(frozen=True)
class Vector(Kind):
    """A list of numbers of one of ``lengths`` (any length when empty)."""

    element: Number = FINITE
    lengths: tuple[int, ...] = ()

    @property
    def expected(self) -> str:
        count = " or ".join(str(n) for n in self.lengths)
        return f"a list of {count + ' ' if count else ''}numbers, each {self.element.expected}"

    def parse(self, value: Any, key: str) -> tuple[float, ...]:
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
            raise ScenarioValueError(key, value, self.expected)
        if self.lengths and len(value) not in self.lengths:
            raise ScenarioValueError(key, list(value), self.expected, f" ({len(value)} numbers)")
        return tuple(
            self.element.parse(item, f"{key}[{index}]") for index, item in enumerate(value)
        )

    def plain(self, value: tuple[float, ...]) -> list[float]:
        return list(value)

    def schema(self) -> dict[str, Any]:
        schema: dict[str, Any] = {"type": "array", "items": self.element.schema()}
        if self.lengths:
            schema["minItems"], schema["maxItems"] = min(self.lengths), max(self.lengths)
        return schema


@dataclass(frozen=True)
class Flag(Kind):
    """true or false."""

    expected: str = "true or false"

    def parse(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise ScenarioValueError(key, value, self.expected)
        return value

    def schema(self) -> dict[str, Any]:
        return {"type": "boolean"}


@dataclass(frozen=True)
class Text(Kind):
    """A string; one of ``choices`` when they are given."""

    choices: tuple[str, ...] = ()

    @property
    def expected(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(choice) for choice in self.choices)
        return "a string"

    def parse(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or (self.choices and value not in self.choices):
            raise ScenarioValueError(key, value, self.expected)
        if "\x00" in value:
            raise ScenarioValueError(key, value, "a string without NUL characters")
        return value

    def schema(self) -> dict[str, Any]:
        return {"enum": list(self.choices)} if self.choices else {"type": "string"}


@dataclass(frozen=True)
class Label(Kind):
    """A name that labels output and never acts as a path."""

    expected: str = (
        "a label of 1 to 128 characters without '/', '\\', '..', control characters or a"
        " leading '.'"
    )

    def parse(self, value: Any, key: str) -> str:
        if (
            not isinstance(value, str)
            or not 0 < len(value) <= 128
            or any(mark in value for mark in ("/", "\\", ".."))
            or value.startswith(".")
            or any(ord(c) < 32 or ord(c) == 127 for c in value)
        ):
            raise ScenarioValueError(key, value, self.expected)
        return value

    def schema(self) -> dict[str, Any]:
        return {"type": "string", "minLength": 1, "maxLength": 128, "pattern": r"^[^./\\][^/\\]*$"}


@dataclass(frozen=True)
class Names(Kind):
    """A list of names; one name alone stands for a list of one."""

    expected: str = "a list of names (strings)"

    def parse(self, value: Any, key: str) -> tuple[str, ...]:
        if isinstance(value, str):
            value = [value]
        if isinstance(value, Mapping) or not isinstance(value, Sequence):
            raise ScenarioValueError(key, value, self.expected)
        for item in value:
            if not isinstance(item, str) or not item or "\x00" in item:
                raise ScenarioValueError(key, value, self.expected)
        return tuple(value)

    def plain(self, value: tuple[str, ...]) -> list[str]:
        return list(value)

    def schema(self) -> dict[str, Any]:
        names = {"type": "array", "items": {"type": "string", "minLength": 1}}
        return {"anyOf": [names, {"type": "string", "minLength": 1}]}


@dataclass(frozen=True)
class Terms(Kind):
    """Sinusoid terms: a list of [amplitude, frequency] pairs."""

    expected: str = "a list of [amplitude, frequency] pairs of finite numbers, frequency >= 0"

    def parse(self, value: Any, key: str) -> tuple[tuple[float, float], ...]:
        if isinstance(value, (str, Mapping)) or not isinstance(value, Sequence):
            raise ScenarioValueError(key, value, self.expected)
        terms = []
        for index, item in enumerate(value):
            if isinstance(item, (str, Mapping)) or not isinstance(item, Sequence) or len(item) != 2:
                raise ScenarioValueError(key, value, self.expected)
            amplitude = FINITE.parse(item[0], f"{key}[{index}][0]")
            frequency = NONNEGATIVE.parse(item[1], f"{key}[{index}][1]")
            terms.append((amplitude, frequency))
        return tuple(terms)

    def plain(self, value: tuple[tuple[float, float], ...]) -> list[list[float]]:
        return [list(term) for term in value]

    def schema(self) -> dict[str, Any]:
        pair = {"type": "array", "items": FINITE.schema(), "minItems": 2, "maxItems": 2}
        return {"type": "array", "items": pair}


@dataclass(frozen=True)
class VectorOrWord(Kind):
    """A list of numbers, or one given word (``"known"``)."""

    vector: Vector
    word: str

    @property
    def expected(self) -> str:
        return f"{self.vector.expected}, or '{self.word}'"

    def parse(self, value: Any, key: str) -> tuple[float, ...] | str:
        if value == self.word:
            return self.word
        if isinstance(value, str):
            raise ScenarioValueError(key, value, self.expected)
        return self.vector.parse(value, key)

    def plain(self, value: tuple[float, ...] | str) -> list[float] | str:
        return value if isinstance(value, str) else list(value)

    def schema(self) -> dict[str, Any]:
        return {"anyOf": [self.vector.schema(), {"const": self.word}]}


@dataclass(frozen=True)
class Sub(Kind):
    """A sub-table of type ``table``."""

    table: type[Table]

    @property
    def expected(self) -> str:
        return f"a table ({', '.join(self.table.key_names())})"

    def parse(self, value: Any, key: str) -> Table:
        if isinstance(value, self.table):
            return value
        if not isinstance(value, Mapping):
            raise ScenarioValueError(key, value, self.expected)
        return self.table.from_dict(value, f"{key}.")

    def plain(self, value: Table) -> dict[str, Any]:
        return value.as_dict()

    def schema(self) -> dict[str, Any]:
        return self.table.schema()


@dataclass(frozen=True)
class SubList(Kind):
    """A list of sub-tables of type ``table`` (TOML's ``[[table]]``)."""

    table: type[Table]

    @property
    def expected(self) -> str:
        return f"a list of tables ({', '.join(self.table.key_names())})"

    def parse(self, value: Any, key: str) -> tuple[Table, ...]:
        if isinstance(value, (str, Mapping)) or not isinstance(value, Sequence):
            raise ScenarioValueError(key, value, self.expected)
        return tuple(Sub(self.table).parse(item, f"{key}[{i}]") for i, item in enumerate(value))

    def plain(self, value: tuple[Table, ...]) -> list[dict[str, Any]]:
        return [item.as_dict() for item in value]

    def schema(self) -> dict[str, Any]:
        return {"type": "array", "items": self.table.schema()}


@dataclass(frozen=True)
class KeyInfo:
    """What the documentation says about a key: its kind, unit and meaning."""

    kind: Kind
    unit: str = ""
    doc: str = ""


def numbers(count: int) -> str:
    """'a list of 1 number', 'a list of 3 numbers': what a vector key of that size holds."""
    return f"a list of {count} number{'' if count == 1 else 's'}"


def key(kind: Kind, default: Any = REQUIRED, *, unit: str = "", doc: str = "") -> Any:
    """A table field holding one value of ``kind`` (``None`` as default: optional)."""
    return dataclasses.field(default=default, metadata={"key": KeyInfo(kind, unit, doc)})


def table(
    kind: type[Table], *, optional: bool = False, required: bool = False, doc: str = ""
) -> Any:
    """A field holding a sub-table: by default its defaults, or absent (None) if ``optional``."""
    info = {"key": KeyInfo(Sub(kind), "", doc)}
    if required:
        return dataclasses.field(default=REQUIRED, metadata=info)
    if optional:
        return dataclasses.field(default=None, metadata=info)
    return dataclasses.field(default_factory=kind, metadata=info)


def tables(kind: type[Table], *, doc: str = "") -> Any:
    """A field holding a list of sub-tables (default: none)."""
    return dataclasses.field(default=(), metadata={"key": KeyInfo(SubList(kind), "", doc)})


@dataclass(frozen=True, kw_only=True)
class Table:
    """A typed table: every field is a key (see the module docstring).

    ``where`` is the table's dotted place in the scenario (``robust.leader.``), used in
    messages only. :meth:`check` is where a table checks keys against each other.
    """

    where: InitVar[str] = ""
    #: What the README and the JSON Schema say the table is for.
    DOC: ClassVar[str] = ""

    def __post_init__(self, where: str) -> None:
        for field in dataclasses.fields(self):
            info: KeyInfo = field.metadata["key"]
            value = getattr(self, field.name)
            if value is REQUIRED:
                raise MissingKeyError(f"{where}{field.name}", info.kind.expected)
            if value is None and field.default is None:
                continue  # an optional key left out
            object.__setattr__(self, field.name, info.kind.parse(value, f"{where}{field.name}"))
        self.check(where)

    def check(self, where: str) -> None:
        """Checks between the table's keys (override); ``where`` prefixes key names."""

    @classmethod
    def key_names(cls) -> list[str]:
        """The keys the table takes, in definition order."""
        return [field.name for field in dataclasses.fields(cls)]

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], where: str = "") -> Table:
        """The table from TOML-like data; a key it does not take is refused, naming the keys."""
        known = cls.key_names()
        for name in raw:
            if name not in known:
                place = f"[{where[:-1]}]" if where else "the scenario's top level"
                raise UnknownKeyError(f"{where}{name}", place, known)
        return cls(**raw, where=where)

    def as_dict(self) -> dict[str, Any]:
        """The table as TOML/JSON data: every key with its value, defaults included."""
        data = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if value is not None:
                data[field.name] = field.metadata["key"].kind.plain(value)
        return data

    @classmethod
    def all_keys(cls, prefix: str = "") -> Iterator[tuple[str, dataclasses.Field, KeyInfo]]:
        """Every key of the table and its sub-tables: (dotted name, field, info)."""
        for field in dataclasses.fields(cls):
            info: KeyInfo = field.metadata["key"]
            name = f"{prefix}{field.name}"
            if isinstance(info.kind, Sub):
                yield name, field, info
                yield from info.kind.table.all_keys(f"{name}.")
            elif isinstance(info.kind, SubList):
                yield name, field, info
                yield from info.kind.table.all_keys(f"{name}[].")
            else:
                yield name, field, info

    @classmethod
    def schema(cls) -> dict[str, Any]:
        """The table's JSON Schema (an object of exactly its keys)."""
        properties, required = {}, []
        for field in dataclasses.fields(cls):
            info: KeyInfo = field.metadata["key"]
            entry = dict(info.kind.schema())
            description = info.doc + (f" [{info.unit}]" if info.unit else "")
            if isinstance(info.kind, (Sub, SubList)):
                description = info.doc or info.kind.table.DOC
            if description:
                entry["description"] = description
            if field.default is REQUIRED:
                required.append(field.name)
            elif field.default is not None and field.default is not dataclasses.MISSING:
                entry["default"] = info.kind.plain(field.default)
            properties[field.name] = entry
        schema: dict[str, Any] = {
            "type": "object",
            "properties": properties,
            "additionalProperties": False,
        }
        if cls.DOC:
            schema["description"] = cls.DOC
        if required:
            schema["required"] = required
        return schema


def default_text(field: dataclasses.Field, info: KeyInfo) -> str:
    """A key's default as the README's key table shows it."""
    if field.default is REQUIRED:
        return "required"
    if field.default is None:
        return "none"
    if field.default is dataclasses.MISSING:
        return "its keys' defaults"
    value = info.kind.plain(field.default)
    if isinstance(value, float):
        return f"{value:g}"
    return repr(value).replace("'", '"') if isinstance(value, str) else str(value)
