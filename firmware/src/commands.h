// commands.h: request handling: the dispatch table of handlers, the one
// running long request with its keepalives, the retry memory (last id and
// its final reply), busy/alarm/hold gating, and the real-time bytes
// (PROTOCOL.md sections 3-5, 7-9).
//
// commands_line/commands_realtime/commands_framing_error are called by
// link_poll; commands_poll once per loop pass. Loop context only.
#pragma once
#include <stdint.h>

#include "link_parse.h"

void commands_init();
void commands_line(const ParsedLine &p);
void commands_realtime(uint8_t b);
void commands_framing_error(ErrCode code);  // E2 / E15 answered with N0
void commands_poll();
