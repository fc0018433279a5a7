"""Shared pieces of the typed records read from disk (data set and campaign manifests).

A record is a frozen pydantic model that keeps every key it does not know (``extra="allow"``) and never
converts a value: each typed field is checked as it was parsed from JSON (an int stays an int, a float
keeps its bits), so :meth:`Record.to_dict` gives back exactly the mapping that was read, and writing it
as before gives the same bytes. :func:`describe` turns a pydantic ``ValidationError`` into the one-line
``field = value: reason`` message of :mod:`simulator.errors`.
"""
from __future__ import annotations

import re
from collections.abc import Callable
from typing import Annotated, Any, ClassVar

from pydantic import BaseModel, BeforeValidator, ConfigDict, ValidationError

from .errors import InputError

__all__ = ["Record", "checked", "describe", "SHA256_HEX"]

SHA256_HEX = re.compile(r"^[0-9a-f]{64}$")
_MAX_INPUT = 80


class Record(BaseModel):
    """Base of the on-disk records: frozen, unknown keys kept as they are, no value converted."""

    model_config = ConfigDict(extra="allow", frozen=True, strict=True)

    #: What the record is, in the message for data that is not a JSON object ("a campaign manifest").
    KIND: ClassVar[str] = "a record"

    @classmethod
    def parse(cls, data: Any, source: str) -> Any:
        """``data`` (a parsed JSON value, or a record of this class, returned as it is) validated as this
        record.

        Raises
        ------
        InputError
            ``SOURCE: holds a list, not KIND (a JSON object)``, or ``SOURCE: field = value: reason`` for
            every bad field (:func:`describe`); ``source`` is put in the message as given.
        """
        if isinstance(data, cls):
            return data
        if not isinstance(data, dict):
            raise InputError(f"{source}: holds a {type(data).__name__}, not {cls.KIND} (a JSON object)")
        try:
            return cls.model_validate(data)
        except ValidationError as error:
            raise InputError(f"{source}: {describe(error)}") from None

    def to_dict(self) -> dict[str, Any]:
        """The record as the JSON-ready mapping it was read from (keys that were absent stay absent)."""
        return self.model_dump(mode="python", exclude_unset=True, by_alias=True)


def checked(kind: Any, test: Callable[[Any], bool], reason: str) -> Any:
    """``kind`` whose value must pass ``test`` before anything else; the value is never converted, and a
    failure reads ``field = value: reason``."""

    def check(value: Any) -> Any:
        if not test(value):
            raise ValueError(reason)
        return value

    return Annotated[kind, BeforeValidator(check)]


def _where(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else f".{part}"
    return out.lstrip(".")


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= _MAX_INPUT else text[:_MAX_INPUT - 3] + "..."


def describe(error: ValidationError) -> str:
    """Every failed field of ``error`` as ``dotted.name = value: reason``, joined by ``"; "`` (one line)."""
    parts = []
    for item in error.errors(include_url=False):
        where = _where(tuple(item["loc"])) or "<record>"
        reason = item["msg"].removeprefix("Value error, ")
        if item["type"] == "missing":
            parts.append(f"{where}: required field is missing")
        elif item["type"] in ("model_type", "model_attributes_type", "dict_type"):
            parts.append(f"{where} = {_shown(item.get('input'))}: must be a mapping (a JSON object)")
        else:
            parts.append(f"{where} = {_shown(item.get('input'))}: {reason}")
    return "; ".join(parts)
