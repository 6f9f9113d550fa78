// heartbeat.cpp: host heartbeat (see heartbeat.h).
#include "heartbeat.h"

#include "clock.h"
#include "safety.h"

static uint32_t timeout_ms;
static uint64_t last_us;

void heartbeat_arm(uint32_t ms) {
  timeout_ms = ms;
  last_us = clock_us();
}

uint32_t heartbeat_timeout_ms() { return timeout_ms; }

void heartbeat_activity() { last_us = clock_us(); }

void heartbeat_poll() {
  if (timeout_ms == 0 || safety_alarm() != A_NONE) return;
  uint64_t now = clock_us();
  if (now - last_us > (uint64_t)timeout_ms * 1000u) {
    last_us = now;  // one alarm per silence
    safety_raise_alarm(A_HEARTBEAT, 0);
  }
}
