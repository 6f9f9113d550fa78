"""The command table of PROTOCOL.md section 7, as data, and its validation.

The firmware has its own C++ table; ``protocol/vectors/host_lines.tsv`` keeps
the two in agreement. Validation here covers only what the table says (verb
known, keys known, required keys present, values of the right form and in
range), never device state (busy, alarm, homed, soft limits).

Order of checks, which decides the code when a line has several faults
(PROTOCOL.md 2.3): the arguments are checked left to right and the first
failing one decides (E7 for an argument the command does not take or a
repeated key, E6 for a bad value); after all arguments, a missing required
argument gives E5; last, values whose range depends on another argument
(``CFG V=``) give E6.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from types import MappingProxyType

from protocol.codes import ErrorCode

INT_RE = re.compile(r"-?[0-9]+")
DECIMAL_RE = re.compile(r"-?[0-9]+(?:\.[0-9]{1,3})?")

#: Largest |µm| a position argument may hold; soft limits (E11) are checked by
#: the device against ``CFG soft_x``/``soft_y``, inside this range.
POSITION_LIMIT_UM = 10_000_000
MAX_DURATION_MS = 600_000
MAX_SEQ_STEPS = 24


class ValueKind(Enum):
    """How an argument's value is written and checked."""

    INT = "int"  # decimal integer, optionally negative, within `ranges`
    MDEG = "mdeg"  # degrees with at most 3 decimals; ranges in millidegrees
    AXES = "axes"  # non-empty subset of `choices` letters, no repeats
    CHOICE = "choice"  # one of `choices`
    CFG_VALUE = "cfg_value"  # integer whose range is given by the CFG key K=


@dataclass(frozen=True)
class ArgSpec:
    """One ``KEY=VALUE`` argument of a command."""

    key: str
    kind: ValueKind
    unit: str = ""
    ranges: tuple[tuple[int, int], ...] = ()  # inclusive (lo, hi) pairs, any may match
    choices: tuple[str, ...] = ()
    required: bool = False
    default: str | None = None


@dataclass(frozen=True)
class SeqOpSpec:
    """One bare operation word of ``SEQ`` and the arguments it takes."""

    op: str
    args: tuple[ArgSpec, ...] = ()
    one_of: tuple[str, ...] = ()  # at least one of these keys must be given
    long: bool = False


@dataclass(frozen=True)
class CommandSpec:
    """One verb of the command table."""

    verb: str
    args: tuple[ArgSpec, ...] = ()
    long: bool = False
    one_of: tuple[str, ...] = ()  # at least one of these keys must be given
    ops: Mapping[str, SeqOpSpec] = field(default_factory=lambda: MappingProxyType({}))
    reply_fields: tuple[str, ...] = ()


@dataclass(frozen=True)
class CfgKey:
    """One configuration key of PROTOCOL.md 7.4."""

    name: str  # lower case, as in replies
    unit: str
    default: int
    lo: int
    hi: int


CFG_KEYS: Mapping[str, CfgKey] = MappingProxyType(
    {
        k.name.upper(): k
        for k in (
            CfgKey("soft_x", "um", 1_300_000, 1_000, 2_000_000),
            CfgKey("soft_y", "um", 1_300_000, 1_000, 2_000_000),
            CfgKey("vmax", "um/s", 150_000, 1_000, 250_000),
            CfgKey("accel", "um/s2", 500_000, 10_000, 5_000_000),
            CfgKey("settle", "ms", 300, 0, 10_000),
            CfgKey("led_max", "ms", 30_000, 1, MAX_DURATION_MS),
            CfgKey("proj_max", "ms", 120_000, 1, MAX_DURATION_MS),
            CfgKey("shut_max", "ms", 30_000, 1, MAX_DURATION_MS),
        )
    }
)

_POS = ((-POSITION_LIMIT_UM, POSITION_LIMIT_UM),)
_MS = ((1, MAX_DURATION_MS),)

ARG_POL_A = ArgSpec("A", ValueKind.MDEG, "deg", ((0, 359_999),), required=True)
ARG_LED_L = ArgSpec("L", ValueKind.INT, "", ((0, 255),), required=True)
ARG_PROJ_ON = ArgSpec("ON", ValueKind.INT, "", ((0, 1),), required=True)
ARG_CAM_C = ArgSpec("C", ValueKind.INT, "mask", ((1, 7),), required=True)
ARG_SHUT_D = ArgSpec("D", ValueKind.INT, "ms", _MS, required=True)
ARG_TRIG_D = ArgSpec("D", ValueKind.INT, "ms", _MS, default="100")
ARG_WAIT_D = ArgSpec("D", ValueKind.INT, "ms", _MS, required=True)

SEQ_OPS: Mapping[str, SeqOpSpec] = MappingProxyType(
    {
        s.op: s
        for s in (
            SeqOpSpec("CLR"),
            SeqOpSpec("RUN", long=True),
            SeqOpSpec("POL", (ARG_POL_A,)),
            SeqOpSpec("LED", (ARG_LED_L,)),
            SeqOpSpec("PROJ", (ARG_PROJ_ON,)),
            SeqOpSpec("SHUT", (ARG_CAM_C, ARG_SHUT_D)),
            SeqOpSpec("TRIG", (ARG_CAM_C, ARG_TRIG_D)),
            SeqOpSpec("WAIT", (ARG_WAIT_D,)),
        )
    }
)

#: Ops of SEQ that append a step (all but CLR and RUN).
SEQ_STEP_OPS: tuple[str, ...] = tuple(op for op in SEQ_OPS if op not in ("CLR", "RUN"))

STATUS_FIELDS: tuple[str, ...] = (
    "state", "x", "y", "pol", "homed", "led", "proj", "cam", "estop", "alarm", "hb",
)  # fmt: skip

COMMANDS: Mapping[str, CommandSpec] = MappingProxyType(
    {
        c.verb: c
        for c in (
            CommandSpec(
                "HELLO",
                reply_fields=("fw", "proto", "build", "boot", "reset", "board", "caps", "cmds"),
            ),
            CommandSpec("PING"),
            CommandSpec("STATUS", reply_fields=STATUS_FIELDS),
            CommandSpec(
                "HOME",
                (ArgSpec("AXES", ValueKind.AXES, choices=("X", "Y", "P"), default="XYP"),),
                long=True,
                reply_fields=("x", "y", "pol", "homed"),
            ),
            CommandSpec(
                "MOVE",
                (
                    ArgSpec("X", ValueKind.INT, "um", _POS),
                    ArgSpec("Y", ValueKind.INT, "um", _POS),
                    ArgSpec("F", ValueKind.INT, "um/s", ((1_000, 250_000),)),
                ),
                long=True,
                one_of=("X", "Y"),
                reply_fields=("x", "y"),
            ),
            CommandSpec("POL", (ARG_POL_A,), long=True, reply_fields=("pol",)),
            CommandSpec("LED", (ARG_LED_L,), reply_fields=("led",)),
            CommandSpec("PROJ", (ARG_PROJ_ON,), reply_fields=("proj",)),
            CommandSpec(
                "SHUT", (ARG_CAM_C, ARG_SHUT_D), long=True, reply_fields=("cam", "t0", "t1")
            ),
            CommandSpec("TRIG", (ARG_CAM_C, ARG_TRIG_D), long=True, reply_fields=("cam",)),
            CommandSpec("DIST", reply_fields=("d1", "d2", "a1", "a2")),
            CommandSpec("SEQ", ops=SEQ_OPS, reply_fields=("n",)),
            CommandSpec(
                "CFG",
                (
                    ArgSpec("K", ValueKind.CHOICE, choices=tuple(CFG_KEYS), required=True),
                    ArgSpec("V", ValueKind.CFG_VALUE),
                ),
                reply_fields=("k", "v"),
            ),
            CommandSpec(
                "HB",
                (ArgSpec("T", ValueKind.INT, "ms", ((0, 0), (100, 60_000)), required=True),),
                reply_fields=("t",),
            ),
            CommandSpec("CLEAR", reply_fields=("state",)),
            CommandSpec("STOP", reply_fields=("state",)),
        )
    }
)

#: Verbs accepted while the device is in ALARM (PROTOCOL.md section 9); CFG
#: only for reading (no V=).
ALARM_VERBS: frozenset[str] = frozenset({"HELLO", "PING", "STATUS", "CFG", "DIST", "CLEAR"})


def parse_int(text: str) -> int | None:
    """Return the integer written as ``text`` (``-?[0-9]+``), or None if it is not one."""
    return int(text) if INT_RE.fullmatch(text) else None


def parse_mdeg(text: str) -> int | None:
    """Return degrees written with at most 3 decimals as millidegrees, or None.

    ``parse_mdeg("45") == 45000``, ``parse_mdeg("0.5") == 500``,
    ``parse_mdeg("1.2345") is None``.
    """
    if not DECIMAL_RE.fullmatch(text):
        return None
    negative = text.startswith("-")
    whole, _, frac = text.lstrip("-").partition(".")
    value = int(whole) * 1000 + int((frac + "000")[:3])
    return -value if negative else value


def _in_ranges(value: int, ranges: tuple[tuple[int, int], ...]) -> bool:
    return any(lo <= value <= hi for lo, hi in ranges)


def value_ok(spec: ArgSpec, text: str) -> bool:
    """True if ``text`` (upper-case) is a valid value for ``spec`` on its own.

    ``CFG_VALUE`` is checked here only for being an integer; its range is
    checked by ``check_request`` against the key.
    """
    if spec.kind is ValueKind.INT:
        number = parse_int(text)
        return number is not None and _in_ranges(number, spec.ranges)
    if spec.kind is ValueKind.MDEG:
        number = parse_mdeg(text)
        return number is not None and _in_ranges(number, spec.ranges)
    if spec.kind is ValueKind.AXES:
        return bool(text) and len(set(text)) == len(text) and set(text) <= set(spec.choices)
    if spec.kind is ValueKind.CHOICE:
        return text in spec.choices
    return parse_int(text) is not None  # CFG_VALUE


def split_arg(token: str) -> tuple[str, str | None]:
    """Split ``KEY=VALUE`` into (key, value); a bare word gives (word, None)."""
    key, sep, value = token.partition("=")
    return (key, value) if sep else (key, None)


def is_long(verb: str, args: tuple[str, ...] = ()) -> bool:
    """True if the request runs long (sends keepalives): HOME, MOVE, POL, SHUT, TRIG, SEQ RUN."""
    spec = COMMANDS.get(verb.upper())
    if spec is None:
        return False
    if spec.ops:
        op = args[0].upper() if args else ""
        return op in spec.ops and spec.ops[op].long
    return spec.long


def check_request(verb: str, args: tuple[str, ...]) -> int:
    """Check a request against the command table.

    Parameters
    ----------
    verb
        Upper-case verb.
    args
        Upper-case argument tokens, each ``KEY=VALUE`` or a bare word, in the
        order given.

    Returns
    -------
    int
        0 if the request is valid, else the E-code the device answers with
        (3, 5, 6 or 7).
    """
    spec = COMMANDS.get(verb)
    if spec is None:
        return ErrorCode.UNKNOWN_COMMAND
    arg_specs: tuple[ArgSpec, ...] = spec.args
    one_of = spec.one_of
    rest = args
    if spec.ops:
        if not args:
            return ErrorCode.MISSING_ARGUMENT
        op_spec = spec.ops.get(args[0]) if split_arg(args[0])[1] is None else None
        if op_spec is None:
            return ErrorCode.UNKNOWN_ARGUMENT
        arg_specs, one_of, rest = op_spec.args, op_spec.one_of, args[1:]
    by_key = {a.key: a for a in arg_specs}
    given: dict[str, str] = {}
    for token in rest:
        key, value = split_arg(token)
        arg = by_key.get(key)
        if value is None or arg is None or key in given:
            return ErrorCode.UNKNOWN_ARGUMENT
        if not value_ok(arg, value):
            return ErrorCode.BAD_VALUE
        given[key] = value
    if any(a.required and a.key not in given for a in arg_specs):
        return ErrorCode.MISSING_ARGUMENT
    if one_of and not any(k in given for k in one_of):
        return ErrorCode.MISSING_ARGUMENT
    for arg in arg_specs:
        if arg.kind is ValueKind.CFG_VALUE and arg.key in given:
            cfg = CFG_KEYS[given["K"]]
            if not cfg.lo <= int(given[arg.key]) <= cfg.hi:
                return ErrorCode.BAD_VALUE
    return 0
