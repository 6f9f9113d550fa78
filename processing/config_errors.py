"""pydantic's validation errors as the problems a config file's user can act on.

The scan config (``edge/config.py``) and the printer profile
(``processing/export/printer_profile.py``) both validate TOML with pydantic
models that refuse unknown keys; each words its own one-line message from
these problems.
"""

from __future__ import annotations

from dataclasses import dataclass

from pydantic import ValidationError

#: Where a problem concerns the whole file rather than one key.
TOP_LEVEL = "(top level)"


@dataclass(frozen=True)
class KeyProblem:
    """One thing wrong in a config file.

    ``key`` is the dotted path of the key (``painting.width_mm``,
    ``glossmeter.print_value.2``), or ``TOP_LEVEL``; ``unknown`` is true for a key
    the model does not know; ``message`` is pydantic's (or a validator's)
    explanation without pydantic's ``"Value error, "`` prefix.
    """

    key: str
    unknown: bool
    message: str


def key_problems(exc: ValidationError) -> list[KeyProblem]:
    """Every problem in ``exc``, in pydantic's order."""
    return [
        KeyProblem(
            key=".".join(str(p) for p in err["loc"]) or TOP_LEVEL,
            unknown=err["type"] == "extra_forbidden",
            message=err["msg"].removeprefix("Value error, "),
        )
        for err in exc.errors()
    ]
