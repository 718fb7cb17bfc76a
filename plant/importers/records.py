"""Free-format records of PSS/E files (``.raw``, ``.dyr``): their fields and typed values.

A record's fields are separated by commas or blanks. A field in single (or double) quotes is
a string and may hold commas, blanks and slashes; an unquoted ``/`` ends the record (what
follows on the line is a comment). Two commas with nothing between them leave a field at its
default (``None`` here). Numbers may use Fortran's ``D`` exponent (``1.0D-3``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fedgrid.plant.network import CaseError

Field = str | None


def split_fields(line: str) -> tuple[list[Field], bool]:
    """The fields of one line and whether an unquoted ``/`` ended it."""
    fields: list[Field] = []
    buf: list[str] = []
    have = False  # the current field has begun (a character or a quote)
    after_blank = False  # the previous field was ended by blanks: a comma now only separates
    quote = ""
    for c in line:
        if quote:
            if c == quote:
                quote = ""
            else:
                buf.append(c)
        elif c in "'\"":
            quote, have, after_blank = c, True, False
        elif c == "/":
            break
        elif c == ",":
            if have:
                fields.append("".join(buf))
            elif not after_blank:
                fields.append(None)
            buf, have, after_blank = [], False, False
        elif c.isspace():
            if have:
                fields.append("".join(buf))
                buf, have, after_blank = [], False, True
        else:
            buf.append(c)
            have, after_blank = True, False
    else:
        if have:
            fields.append("".join(buf))
        return fields, False
    if have:
        fields.append("".join(buf))
    return fields, True


def parse_number(text: str) -> float:
    """A finite float from ``text`` (``D`` exponents allowed); ValueError otherwise."""
    value = float(text.strip().replace("D", "E").replace("d", "e"))
    if not math.isfinite(value):
        raise ValueError("not finite")
    return value


@dataclass(frozen=True)
class Record:
    """One record (one line of a multi-line record) and where it was read, for messages."""

    fields: tuple[Field, ...]
    where: str  # "case.raw:12 (generator data)"

    def __len__(self) -> int:
        return len(self.fields)

    def _raw(self, i: int) -> str | None:
        if i >= len(self.fields) or self.fields[i] is None:
            return None
        return self.fields[i]

    def text(self, i: int, default: str = "") -> str:
        v = self._raw(i)
        return default if v is None else v.strip()

    def number(self, i: int, name: str, default: float | None = None) -> float:
        """Field ``i`` (``name`` in the format's manual) as a finite float; ``default`` when it
        is absent, CaseError when it is absent without a default or is not a number."""
        v = self._raw(i)
        if v is None or not v.strip():
            if default is None:
                raise CaseError(f"{self.where}: no {name} (field {i + 1})")
            return default
        try:
            return parse_number(v)
        except ValueError:
            raise CaseError(f"{self.where}: {name} (field {i + 1}) is not a number: {v.strip()[:20]!r}") from None

    def integer(self, i: int, name: str, default: int | None = None) -> int:
        value = self.number(i, name, None if default is None else float(default))
        if value != int(value) or abs(value) > 2**53:
            raise CaseError(f"{self.where}: {name} (field {i + 1}) is not a whole number: {value!r}")
        return int(value)
