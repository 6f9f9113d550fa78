// link_parse.h: host-line framing of PROTOCOL.md sections 2-4 in plain C++
// (Arduino-free; host g++ tests and fuzzes it).
//
//  - LinkSplitter pulls real-time bytes out of the byte stream and cuts lines,
//    exactly like protocol.codec.HostStreamSplitter.
//  - link_parse_line gives the verdict of one line, exactly like
//    protocol.codec.parse_host_line: framing (length, characters, CRC, id,
//    grammar) then the command table (cmd_check).
//
// Called from the loop (link.cpp) only, never from an ISR.
#pragma once
#include <stddef.h>
#include <stdint.h>

#include "cmd_table.h"

enum : uint8_t {
  LINK_MAX_HOST_LINE = 60,  // bytes including the LF
  LINK_MAX_BODY = LINK_MAX_HOST_LINE - 1,
  RT_STATUS = '?',
  RT_HOLD = '!',
  RT_RESUME = '~',
  RT_STOP = 0x18,
};

uint16_t crc16_ccitt_false(const uint8_t *data, size_t len);
uint16_t crc16_update(uint16_t crc, uint8_t byte);

inline bool link_is_realtime(uint8_t b) {
  return b == RT_STATUS || b == RT_HOLD || b == RT_RESUME || b == RT_STOP;
}

enum LinkInput : uint8_t {
  LI_NONE,      // byte consumed, nothing complete
  LI_REALTIME,  // a real-time byte (the byte itself is returned in *rt)
  LI_LINE,      // a complete line: line()/length()
  LI_OVERLONG,  // a line of more than 59 bytes ended: answer err N0 E2
  LI_OVERRUN,   // a line during which input was lost ended: answer err N0 E15
};

class LinkSplitter {
 public:
  LinkSplitter() : len_(0), overlong_(false), overrun_(false), delivered_(false) {}
  // Feed one received byte.
  LinkInput feed(uint8_t b, uint8_t *rt);
  // Input was lost (receive buffer full): the line being received is void.
  void mark_overrun() {
    overrun_ = true;
    len_ = 0;
    delivered_ = false;
  }
  const uint8_t *line() const { return buf_; }
  uint8_t length() const { return len_; }
  // Bytes of the half-received line held (never more than 59).
  uint8_t pending() const { return len_; }

 private:
  uint8_t buf_[LINK_MAX_BODY];
  uint8_t len_;
  bool overlong_;
  bool overrun_;
  bool delivered_;  // buf_ holds a delivered line, emptied by the next byte
};

struct ParsedLine {
  ErrCode code;  // E_OK or the E-code of the err reply
  uint16_t id;   // id the reply carries (0 when absent or not trusted)
  Request req;   // valid when code == E_OK (verb, op and values)
  // Normalised tokens (upper case, joined by one space, id and CRC left out).
  char norm[LINK_MAX_HOST_LINE];
};

// Verdict of one line (without LF; CRs are ignored). len may exceed 59 (E2).
void link_parse_line(const uint8_t *line, size_t len, ParsedLine *out);
