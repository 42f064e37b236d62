"""Message definitions: the ROS 2 ``.msg`` text of each type is the single source of truth.

Each message class is a slotted dataclass decorated with :func:`message`, which parses the ``.msg``
text, checks that the dataclass fields match it name for name and in order, and registers the
type. The codec (:mod:`shared.msgs.cdr`) and the schema texts (:mod:`shared.msgs.schema`) are
derived from the parsed definitions, so no field list is written twice.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from shared.msgs.errors import UnknownMessageTypeError

#: ROS 2 primitive type → little-endian ``struct`` / numpy format code.
PRIMITIVE_FORMATS: dict[str, str] = {
    "bool": "?",
    "byte": "B",
    "char": "B",
    "uint8": "B",
    "int8": "b",
    "uint16": "H",
    "int16": "h",
    "uint32": "I",
    "int32": "i",
    "uint64": "Q",
    "int64": "q",
    "float32": "f",
    "float64": "d",
}
STRING_TYPE = "string"
BYTE_TYPES = frozenset({"uint8", "byte", "char"})

_ARRAY_RE = re.compile(r"^(?P<base>[A-Za-z0-9_/]+)(?P<array>\[(?P<size>\d*)\])?$")
_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")
_CONSTANT_RE = re.compile(r"^[A-Z][A-Z0-9_]*$")


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """One field of a message: ``base`` is a primitive, ``string`` or a full type name."""

    name: str
    base: str
    is_array: bool = False
    #: Element count of a fixed-size array (``float64[36]``); ``None`` for sequences.
    size: int | None = None

    @property
    def is_primitive(self) -> bool:
        return self.base in PRIMITIVE_FORMATS

    @property
    def is_string(self) -> bool:
        return self.base == STRING_TYPE

    @property
    def is_message(self) -> bool:
        return not (self.is_primitive or self.is_string)


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """A parsed ``.msg`` definition bound to its Python class."""

    full_name: str  # "sensor_msgs/msg/LaserScan"
    cls: type
    fields: tuple[FieldSpec, ...]
    constants: tuple[tuple[str, str, str], ...]  # (type, NAME, value text)
    text: str  # the definition as written into schemas

    @property
    def short_name(self) -> str:
        """``sensor_msgs/LaserScan``, the form used in ``MSG:`` schema headers."""
        pkg, _, name = self.full_name.split("/")
        return f"{pkg}/{name}"


class Message:
    """Base of every message class: field-wise equality that understands numpy arrays."""

    __slots__ = ()

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(
            _values_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
        )

    __hash__ = None  # type: ignore[assignment]


def _values_equal(a: Any, b: Any) -> bool:
    """Equality with NaN == NaN, as a decoded copy of a scan with NaN ranges should compare."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a_arr, b_arr = np.asarray(a), np.asarray(b)
        if a_arr.shape != b_arr.shape:
            return False
        nan_ok = a_arr.dtype.kind == "f" and b_arr.dtype.kind == "f"
        return bool(np.array_equal(a_arr, b_arr, equal_nan=nan_ok))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_values_equal(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


#: Every registered type by full name ("sensor_msgs/msg/LaserScan").
REGISTRY: dict[str, MessageSpec] = {}
_BY_CLASS: dict[type, MessageSpec] = {}

M = TypeVar("M", bound=type)


def full_type_name(name: str, package: str) -> str:
    """Resolve ``Pose`` / ``geometry_msgs/Pose`` / ``geometry_msgs/msg/Pose`` to the full name."""
    parts = name.split("/")
    if len(parts) == 1:
        return f"{package}/msg/{parts[0]}"
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3 and parts[1] == "msg":
        return name
    raise UnknownMessageTypeError(f"not a ROS 2 message type name: {name!r}")


def parse_definition(
    text: str, package: str
) -> tuple[tuple[FieldSpec, ...], tuple[tuple[str, str, str], ...]]:
    """Parse ``.msg`` text (fields, constants; ``#`` comments) into field specs."""
    fields: list[FieldSpec] = []
    constants: list[tuple[str, str, str]] = []
    for raw_line in text.splitlines():
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        type_text, _, rest = line.partition(" ")
        rest = rest.strip()
        if "=" in rest:
            name, _, value = rest.partition("=")
            if type_text not in PRIMITIVE_FORMATS or not _CONSTANT_RE.match(name.strip()):
                raise ValueError(f"bad constant line in {package}: {raw_line!r}")
            constants.append((type_text, name.strip(), value.strip()))
            continue
        name = rest.split()[0] if rest else ""
        match = _ARRAY_RE.match(type_text)
        if match is None or not _NAME_RE.match(name):
            raise ValueError(f"bad field line in {package}: {raw_line!r}")
        base = match["base"]
        if base not in PRIMITIVE_FORMATS and base != STRING_TYPE:
            base = full_type_name(base, package)
        size = int(match["size"]) if match["size"] else None
        fields.append(FieldSpec(name, base, is_array=match["array"] is not None, size=size))
    return tuple(fields), tuple(constants)


def message(full_name: str, definition: str) -> Callable[[M], M]:
    """Class decorator: register a dataclass as the ROS 2 type ``full_name``."""

    def register(cls: M) -> M:
        package = full_name.split("/")[0]
        fields, constants = parse_definition(definition, package)
        names = tuple(f.name for f in dataclasses.fields(cls))
        if names != tuple(f.name for f in fields):
            raise TypeError(f"{cls.__name__} fields {names} do not match {full_name}")
        for field in fields:
            if field.is_message and field.base not in REGISTRY:
                raise TypeError(f"{full_name}.{field.name}: {field.base} is not registered yet")
        for _, const_name, value in constants:
            if str(getattr(cls, const_name, None)) != value:
                raise TypeError(f"{cls.__name__}.{const_name} must be the class constant {value}")
        text = "\n".join(line.strip() for line in definition.strip().splitlines())
        spec = MessageSpec(full_name, cls, fields, constants, text)
        REGISTRY[full_name] = spec
        _BY_CLASS[cls] = spec
        return cls

    return register


def spec_of(type_or_msg: str | type | object) -> MessageSpec:
    """The spec of a type name (either ``pkg/msg/Name`` or ``pkg/Name``), class or instance."""
    if isinstance(type_or_msg, str):
        try:
            return REGISTRY[full_type_name(type_or_msg, "")]
        except KeyError:
            raise UnknownMessageTypeError(f"unknown message type {type_or_msg!r}") from None
    cls = type_or_msg if isinstance(type_or_msg, type) else type(type_or_msg)
    try:
        return _BY_CLASS[cls]
    except KeyError:
        raise UnknownMessageTypeError(f"{cls.__name__} is not a registered message") from None
