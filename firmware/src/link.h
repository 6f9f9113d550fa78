// link.h: UART0 at 250000 baud. Reads every available byte each loop pass,
// feeds the splitter of link_parse, hands real-time bytes and complete lines
// to the command layer at once, and writes device lines. Also owns the ev/al
// sequence counter. The loop never waits on input.
//
// All functions are called from the loop only.
#pragma once
#include <stdint.h>

#include "link_format.h"
#include "link_parse.h"

void link_init();
// Reads what has arrived; calls commands_realtime / commands_line.
void link_poll();
// Finishes (CRC, LF) and sends a device line; w keeps the finished line.
void link_send(LineWriter &w);
// Sends bytes of an already finished line (a stored reply).
void link_send_raw(const char *data, uint8_t len);
// Starts an "ev <seq> t=<us> NAME" line in w.
void link_begin_event(LineWriter &w, const char *name);
void link_begin_event_at(LineWriter &w, const char *name, uint64_t t_us);
// Starts an "al <seq> t=<us> A<code>" line in w.
void link_begin_alarm(LineWriter &w, uint8_t code);
