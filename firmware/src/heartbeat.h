// heartbeat.h: host heartbeat (PROTOCOL.md 9, A2). Any received byte counts
// as activity; when armed and the host is silent for T ms, alarm A2.
//
// heartbeat_activity is called by link_poll, the rest from the loop.
#pragma once
#include <stdint.h>

void heartbeat_arm(uint32_t timeout_ms);  // 0 disarms
uint32_t heartbeat_timeout_ms();
void heartbeat_activity();
void heartbeat_poll();
