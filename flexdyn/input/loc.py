"""Places in a scene file (:class:`Loc`, the one-line errors naming the file and the key)
and the small rules every table's reader shares: suggestions for a misspelt name, read-only
arrays, keys allowed only without others. A leaf of the input layer (split from
:mod:`flexdyn.input.values`, so that the readers of frames and panels need not import the
schema's conversions).
"""

from __future__ import annotations

import difflib
import json
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexdyn.errors import InputError


# --- locations and messages -----------------------------------------------------------


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


def _key_text(name: str) -> str:
    """A key as written in a dotted TOML path (quoted if it is not a bare key)."""
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)


@dataclass(frozen=True)
class Loc:
    """A place in a scene file: the file as given and a dotted key path."""

    file: str
    dotted: str = ""

    def child(self, name: str) -> Loc:
        part = _key_text(name)
        return Loc(self.file, f"{self.dotted}.{part}" if self.dotted else part)

    def index(self, i: int) -> Loc:
        return Loc(self.file, f"{self.dotted}[{i}]")

    def __str__(self) -> str:
        return _one_line(f"{self.file}: {self.dotted}" if self.dotted else self.file)

    def error(self, reason: str) -> InputError:
        return InputError(str(self), _one_line(reason))


def _toml_type(value: Any) -> str:
    kinds = ((bool, "boolean"), (int, "integer"), (float, "float"), (str, "string"),
             (list, "array"), (dict, "table"))
    return next((name for kind, name in kinds if isinstance(value, kind)), "date/time")


def _got(value: Any) -> str:
    if isinstance(value, (dict, list)):
        return f"got {_toml_type(value)}"
    text = repr(value) if not isinstance(value, bool) else str(value).lower()
    return f"got {_toml_type(value)} {text[:40]}"


def _length(value: Any) -> str:
    return f" of length {len(value)}" if isinstance(value, list) else ""


def _did_you_mean(name: str, known: list[str], listing: str = "known",
                  empty: str = "none defined") -> str:
    """The one hint of a misspelt name: " (did you mean 'x'?)", else the ``listing`` of the
    known names, else ``empty`` (in parentheses, after a space)."""
    match = difflib.get_close_matches(name, known, n=1)
    if match:
        return f" (did you mean '{match[0]}'?)"
    return f" ({listing}: {', '.join(known)})" if known else f" ({empty})"


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def zeros_factory(*shape):
    """A dataclass default factory of a read-only zero array."""
    return lambda: _frozen(np.zeros(shape))


def only_with(values: dict[str, Any], names: tuple, loc: Loc, reason: str) -> None:
    """An InputError for the first of ``names`` given: "not allowed ``reason``"."""
    for name in names:
        if values[name] is not None:
            raise loc.child(name).error(f"not allowed {reason}")
