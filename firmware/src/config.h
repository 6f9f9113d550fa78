// config.h: the CFG keys of PROTOCOL.md 7.4 (names, units, defaults, ranges)
// and their current values. Arduino-free. Values live in RAM and are reset at
// boot (config_reset from setup).
//
// Called from the loop only. Motion and lights read values when a request
// starts, so a CFG change never alters a move in progress.
#pragma once
#include <stdint.h>

enum CfgKey : uint8_t {
  CFG_SOFT_X,
  CFG_SOFT_Y,
  CFG_VMAX,
  CFG_ACCEL,
  CFG_SETTLE,
  CFG_LED_MAX,
  CFG_PROJ_MAX,
  CFG_SHUT_MAX,
  CFG_COUNT
};

struct CfgKeySpec {
  const char *name;  // lower case, as in replies
  int32_t def, lo, hi;
};

const CfgKeySpec &config_spec(CfgKey k);
// Upper-case lookup of a key name (len bytes); CFG_COUNT when unknown.
CfgKey config_find(const char *upper, uint8_t len);

void config_reset();
int32_t config_get(CfgKey k);
// Sets a value already range-checked by the command table.
void config_set(CfgKey k, int32_t v);
