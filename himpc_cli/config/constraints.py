"""Value constraints declared next to the config fields they constrain.

OmegaConf 2.3 structured configs check types only (and do not take ``typing.Literal``),
so the allowed choices and ranges of a field are declared in its dataclass metadata::

    globalisation: str = checked("line_search", choices=("line_search", "trust_region"))
    trust_radius: float = checked(0.05, gt=0.0)
    gain: list[float] = checked(factory=lambda: [2.0, 2.0, 2.0], lengths=(1, 3), ge=0.0)

``config/validate.py`` (``check_declared``) walks every dataclass field of a composed
stage config and applies these before any work. For a list the length constraints apply
to the list and the value constraints to every entry (nested lists too). Independently
of any declaration, every float (and float entry) must be finite unless the field
declares ``finite=False``. ``None`` (a field typed ``X | None``) is always accepted.

Dependency-free (dataclasses only), as the schema modules import it at start-up.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field
from typing import Any

METADATA_KEY = "constraint"
"""Key of the ``Constraint`` in a dataclass field's metadata."""


@dataclass(frozen=True)
class Constraint:
    """Allowed values of one field (of each entry, for a list field)."""

    choices: tuple[Any, ...] | None = None
    """The allowed values."""
    ge: float | None = None
    """Least allowed value (inclusive)."""
    gt: float | None = None
    """Values must exceed this."""
    le: float | None = None
    """Largest allowed value (inclusive)."""
    lt: float | None = None
    """Values must be below this."""
    lengths: tuple[int, ...] | None = None
    """Allowed lengths of a list field."""
    min_length: int | None = None
    """Least length of a list field."""
    same_length_as: str | None = None
    """A list field needs as many entries as this sibling list field."""
    finite: bool = True
    """Floats must be finite (nan and ±inf rejected)."""

    def range_text(self) -> str:
        """The numeric range in interval notation, e.g. ``(0, 1]`` or ``>= 0``."""
        low = self.gt if self.gt is not None else self.ge
        high = self.lt if self.lt is not None else self.le
        if low is not None and high is not None:
            return (
                f"in {'(' if self.gt is not None else '['}{low:g}, {high:g}"
                f"{')' if self.lt is not None else ']'}"
            )
        if low is not None:
            return f"{'>' if self.gt is not None else '>='} {low:g}"
        if high is not None:
            return f"{'<' if self.lt is not None else '<='} {high:g}"
        return ""

    def value_error(self, value: Any) -> str | None:
        """Why ``value`` (a scalar) breaks this constraint, or None."""
        if self.choices is not None and value not in self.choices:
            return f"must be one of {', '.join(str(c) for c in self.choices)}, got {value!r}"
        if isinstance(value, bool) or not isinstance(value, int | float):
            return None
        if isinstance(value, float) and math.isnan(value):
            return None  # reported as not finite
        if (
            (self.ge is not None and not value >= self.ge)
            or (self.gt is not None and not value > self.gt)
            or (self.le is not None and not value <= self.le)
            or (self.lt is not None and not value < self.lt)
        ):
            return f"must be {self.range_text()}, got {value!r}"
        return None

    def length_error(self, n: int) -> str | None:
        """Why a list of ``n`` entries breaks this constraint, or None."""
        if self.lengths is not None and n not in self.lengths:
            counts = " or ".join(str(k) for k in self.lengths)
            return f"needs {counts} entries, got {n}"
        if self.min_length is not None and n < self.min_length:
            return f"needs at least {self.min_length} entries, got {n}"
        return None


def checked(default: Any = MISSING, *, factory: Any = MISSING, **constraint: Any) -> Any:
    """A dataclass ``field`` with a default (or default ``factory``) and the value
    constraints of ``Constraint`` (``choices``, ``ge``, ``gt``, ``le``, ``lt``,
    ``lengths``, ``min_length``, ``same_length_as``, ``finite``) in its metadata."""
    metadata = {METADATA_KEY: Constraint(**constraint)}
    if factory is not MISSING:
        return field(default_factory=factory, metadata=metadata)
    return field(default=default, metadata=metadata)


def constraint_of(f: Any) -> Constraint | None:
    """The ``Constraint`` declared on dataclass field ``f`` (None: none declared)."""
    return f.metadata.get(METADATA_KEY)
