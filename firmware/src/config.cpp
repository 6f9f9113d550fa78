// config.cpp: CFG key table and values (see config.h).
#include "config.h"

static const CfgKeySpec kSpecs[CFG_COUNT] = {
    {"soft_x", 1300000, 1000, 2000000},  {"soft_y", 1300000, 1000, 2000000},
    {"vmax", 150000, 1000, 250000},      {"accel", 500000, 10000, 5000000},
    {"settle", 300, 0, 10000},           {"led_max", 30000, 1, 600000},
    {"proj_max", 120000, 1, 600000},     {"shut_max", 30000, 1, 600000},
};

static int32_t values[CFG_COUNT];

const CfgKeySpec &config_spec(CfgKey k) { return kSpecs[k]; }

CfgKey config_find(const char *upper, uint8_t len) {
  for (uint8_t k = 0; k < CFG_COUNT; ++k) {
    const char *n = kSpecs[k].name;
    uint8_t i = 0;
    while (i < len && n[i] != '\0') {
      char c = n[i];
      if (c >= 'a' && c <= 'z') c = (char)(c - 'a' + 'A');
      if (c != upper[i]) break;
      ++i;
    }
    if (i == len && n[i] == '\0') return (CfgKey)k;
  }
  return CFG_COUNT;
}

void config_reset() {
  for (uint8_t k = 0; k < CFG_COUNT; ++k) values[k] = kSpecs[k].def;
}

int32_t config_get(CfgKey k) { return values[k]; }

void config_set(CfgKey k, int32_t v) { values[k] = v; }
