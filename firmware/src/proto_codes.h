// proto_codes.h: the numeric error and alarm codes of PROTOCOL.md section 10.
// Arduino-free. Texts live on the host (protocol/codes.toml), never here.
#pragma once
#include <stdint.h>

enum ErrCode : uint8_t {
  E_OK = 0,
  E_CRC = 1,
  E_TOO_LONG = 2,
  E_UNKNOWN_CMD = 3,
  E_MALFORMED = 4,
  E_MISSING_ARG = 5,
  E_BAD_VALUE = 6,
  E_UNKNOWN_ARG = 7,
  E_BUSY = 8,
  E_ALARM = 9,
  E_NOT_HOMED = 10,
  E_SOFT_LIMIT = 11,
  E_STOPPED = 12,
  E_HOMING_FAILED = 13,
  E_SEQUENCE = 14,
  E_OVERRUN = 15,
  E_ESTOP_ACTIVE = 16,
  E_LIMIT_HIT = 17,
};

enum AlarmCode : uint8_t {
  A_NONE = 0,
  A_ESTOP = 1,
  A_HEARTBEAT = 2,
  A_HARD_LIMIT = 3,
};
