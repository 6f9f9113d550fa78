// link_format.h: builds device lines (PROTOCOL.md 2.2): tokens joined by one
// space, then *CRC and LF. Arduino-free. A line that would exceed 240 bytes
// is cut at a token boundary and marked truncated (tests assert it never is).
//
// Called from the loop only: every line the device sends is built here.
#pragma once
#include <stdint.h>

enum : uint8_t { LINK_MAX_DEVICE_LINE = 240 };

class LineWriter {
 public:
  LineWriter() { reset(); }
  void reset();
  // Appends one token (a space is put before all but the first).
  void token(const char *s);
  void key_str(const char *key, const char *value);
  void key_u32(const char *key, uint32_t v);
  void key_i32(const char *key, int32_t v);
  void key_u64(const char *key, uint64_t v);
  // A token made of a prefix letter and a number: N12, E4, A3.
  void tagged(char prefix, uint32_t v);
  void number(uint32_t v);
  // Finishes the line with *CRC and LF; returns its length.
  uint8_t finish();
  const char *data() const { return buf_; }
  uint8_t length() const { return len_; }
  bool truncated() const { return truncated_; }

 private:
  void begin_token();
  void put(char c) {
    if (truncated_) return;
    if (len_ >= LINK_MAX_DEVICE_LINE - 6) {  // room for "*XXXX\n"
      truncated_ = true;
      len_ = token_start_ > 0 ? (uint8_t)(token_start_ - 1) : 0;  // drop the partial token
      return;
    }
    buf_[len_++] = c;
  }
  void put_u64(uint64_t v);
  char buf_[LINK_MAX_DEVICE_LINE + 1];
  uint8_t len_;
  uint8_t token_start_;
  bool truncated_;
};
