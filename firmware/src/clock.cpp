// clock.cpp: 64-bit microsecond clock (see clock.h).
#include "clock.h"

#include <Arduino.h>

static uint64_t total_us;
static uint32_t last_micros;

uint64_t clock_us() {
  uint32_t now = micros();
  total_us += (uint32_t)(now - last_micros);  // unsigned difference survives the 32-bit wrap
  last_micros = now;
  return total_us;
}
