// link.cpp: serial link (see link.h).
#include "link.h"

#include <Arduino.h>

#include "clock.h"
#include "commands.h"
#include "heartbeat.h"

static LinkSplitter splitter;
static uint16_t event_seq;

void link_init() {
  Serial.begin(250000);  // U2X, UBRR 3: exact at 16 MHz
}

static uint16_t next_seq() {
  event_seq = event_seq >= 65535 ? 1 : (uint16_t)(event_seq + 1);
  return event_seq;
}

void link_begin_event_at(LineWriter &w, const char *name, uint64_t t_us) {
  w.reset();
  w.token("ev");
  w.number(next_seq());
  w.key_u64("t", t_us);
  w.token(name);
}

void link_begin_event(LineWriter &w, const char *name) { link_begin_event_at(w, name, clock_us()); }

void link_begin_alarm(LineWriter &w, uint8_t code) {
  w.reset();
  w.token("al");
  w.number(next_seq());
  w.key_u64("t", clock_us());
  w.tagged('A', code);
}

void link_send(LineWriter &w) {
  w.finish();
  link_send_raw(w.data(), w.length());
}

void link_send_raw(const char *data, uint8_t len) { Serial.write((const uint8_t *)data, len); }

void link_poll() {
  int avail = Serial.available();
  if (avail <= 0) return;
  // A full receive buffer means bytes may have been dropped by the core's
  // RX interrupt: the line being received cannot be trusted (E15).
  if (avail >= SERIAL_RX_BUFFER_SIZE - 1) splitter.mark_overrun();
  heartbeat_activity();
  while (avail-- > 0) {
    uint8_t b = (uint8_t)Serial.read();
    uint8_t rt = 0;
    switch (splitter.feed(b, &rt)) {
      case LI_REALTIME:
        commands_realtime(rt);
        break;
      case LI_LINE: {
        ParsedLine p;
        link_parse_line(splitter.line(), splitter.length(), &p);
        commands_line(p);
        break;
      }
      case LI_OVERLONG:
        commands_framing_error(E_TOO_LONG);
        break;
      case LI_OVERRUN:
        commands_framing_error(E_OVERRUN);
        break;
      case LI_NONE:
        break;
    }
  }
}
