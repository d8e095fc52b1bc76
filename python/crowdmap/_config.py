"""Validated settings: frozen pydantic dataclasses whose errors are one-line `InputError`s.

Every settings class of crowdmap (the experiments' configurations and the models' settings
they hold) is declared with `settings` and typed with the constrained aliases below, so a
negative duration or a share above one is refused where it is written, with the class and
field named, and `dataclasses.replace` and `dataclasses.asdict` work as on any dataclass.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Annotated, Any, TypeVar, cast, dataclass_transform

import pydantic.dataclasses
from pydantic import BeforeValidator, ConfigDict, Field, Strict, ValidationError

from crowdmap.errors import InputError

T = TypeVar("T")


def _not_bool(value: object) -> object:
    """Refuse True/False where a number belongs (pydantic's lax mode reads them as 1 and 0)."""
    if isinstance(value, bool):
        raise ValueError("expected a number, not a true/false flag")
    return value


_NUMBER = BeforeValidator(_not_bool)

#: A finite number > 0 (a duration in s, a distance in m, a rate).
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False), _NUMBER]
#: A number > 0 that may be infinite (inf turns a limit or a check off).
PositiveOrInf = Annotated[float, Field(gt=0), _NUMBER]
#: A finite number >= 0.
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False), _NUMBER]
#: A number >= 0 that may be infinite.
NonNegativeOrInf = Annotated[float, Field(ge=0), _NUMBER]
#: A finite share in [0, 1] (a probability, a fraction).
Share = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False), _NUMBER]
#: A finite share in (0, 1].
PositiveShare = Annotated[float, Field(gt=0, le=1, allow_inf_nan=False), _NUMBER]
#: A finite number.
Finite = Annotated[float, Field(allow_inf_nan=False), _NUMBER]
#: True or False, nothing that converts to them ("yes", 1).
Flag = Annotated[bool, Strict()]
#: An integer >= 1.
Count = Annotated[int, Field(ge=1), _NUMBER]
#: An integer >= 0.
NonNegativeCount = Annotated[int, Field(ge=0), _NUMBER]

_CONFIG = ConfigDict(extra="forbid", arbitrary_types_allowed=True)


def _input_error(name: str, error: ValidationError) -> InputError:
    """The first error as one line naming the class and field (an `InputError` raised by
    the class's own checks, which pydantic wraps, is passed on as it was)."""
    first = error.errors()[0]
    raised = first.get("ctx", {}).get("error")
    if isinstance(raised, InputError):
        return raised
    where = ".".join(str(p) for p in first["loc"]) or "arguments"
    msg = first["msg"].lower().removeprefix("value error, ")
    return InputError(f"{name}.{where}: {msg}, got {first.get('input')!r}")


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, Field))
def settings(cls: type[T]) -> type[T]:
    """Make `cls` a frozen, validated pydantic dataclass (no extra fields) that raises
    `InputError` naming ``Class.field`` on a value of the wrong type or out of range."""
    validated: Any = pydantic.dataclasses.dataclass(frozen=True, config=_CONFIG)(cls)
    init: Callable[..., None] = validated.__init__

    @functools.wraps(init)
    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        try:
            init(self, *args, **kwargs)
        except ValidationError as exc:
            raise _input_error(cls.__name__, exc) from None

    validated.__init__ = __init__
    return cast("type[T]", validated)
