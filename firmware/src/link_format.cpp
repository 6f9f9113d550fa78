// link_format.cpp: device line builder (see link_format.h).
#include "link_format.h"


#include "link_parse.h"

void LineWriter::reset() {
  len_ = 0;
  token_start_ = 0;
  truncated_ = false;
  buf_[0] = '\0';
}

void LineWriter::begin_token() {
  if (len_ > 0) put(' ');
  token_start_ = len_;
}


// Decimal digits of v by subtracting powers of ten: no division at all,
// which on the AVR (a generic 32-bit division per digit in ultoa, thousands
// of cycles for 64 bits) would cost more than the rest of a line.
static const uint32_t kPow10[10] = {1000000000UL, 100000000UL, 10000000UL, 1000000UL, 100000UL,
                                    10000UL,      1000UL,      100UL,      10UL,      1UL};

static uint8_t digits_u32(uint32_t v, char *out) {
  uint8_t n = 0;
  for (uint8_t k = 0; k < 10; ++k) {
    char d = '0';
    while (v >= kPow10[k]) {
      v -= kPow10[k];
      ++d;
    }
    if (d != '0' || n > 0 || k == 9) out[n++] = d;
  }
  out[n] = '\0';
  return n;
}

void LineWriter::put_u64(uint64_t v) {
  char buf[12];
  if ((v >> 32) == 0) {
    uint8_t n = digits_u32((uint32_t)v, buf);
    for (uint8_t i = 0; i < n; ++i) put(buf[i]);
    return;
  }
  // v = high * 1e9 + low (one 64-bit division, only after 71 minutes of uptime).
  uint64_t high = v / 1000000000u;
  uint32_t low = (uint32_t)(v - high * 1000000000u);
  put_u64(high);
  uint8_t n = digits_u32(low, buf);
  for (uint8_t i = n; i < 9; ++i) put('0');
  for (uint8_t i = 0; i < n; ++i) put(buf[i]);
}

void LineWriter::token(const char *s) {
  begin_token();
  while (*s) put(*s++);
}

void LineWriter::key_str(const char *key, const char *value) {
  begin_token();
  while (*key) put(*key++);
  put('=');
  while (*value) put(*value++);
}

void LineWriter::key_u32(const char *key, uint32_t v) {
  begin_token();
  while (*key) put(*key++);
  put('=');
  put_u64(v);
}

void LineWriter::key_i32(const char *key, int32_t v) {
  begin_token();
  while (*key) put(*key++);
  put('=');
  if (v < 0) {
    put('-');
    put_u64((uint64_t)(-(int64_t)v));
  } else {
    put_u64((uint64_t)v);
  }
}

void LineWriter::key_u64(const char *key, uint64_t v) {
  begin_token();
  while (*key) put(*key++);
  put('=');
  put_u64(v);
}

void LineWriter::tagged(char prefix, uint32_t v) {
  begin_token();
  put(prefix);
  put_u64(v);
}

void LineWriter::number(uint32_t v) {
  begin_token();
  put_u64(v);
}

uint8_t LineWriter::finish() {
  static const char hex[] = "0123456789ABCDEF";
  uint16_t crc = crc16_ccitt_false((const uint8_t *)buf_, len_);
  buf_[len_++] = '*';
  for (int shift = 12; shift >= 0; shift -= 4) buf_[len_++] = hex[(crc >> shift) & 0xF];
  buf_[len_++] = '\n';
  buf_[len_] = '\0';
  return len_;
}
