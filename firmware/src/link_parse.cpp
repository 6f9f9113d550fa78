// link_parse.cpp: framing and tokenising of host lines (see link_parse.h).
#include "link_parse.h"

#ifdef __AVR__
#include <util/crc16.h>
#endif

uint16_t crc16_update(uint16_t crc, uint8_t byte) {
#ifdef __AVR__
  return _crc_xmodem_update(crc, byte);  // the same polynomial, MSB first, in asm
#endif
  crc ^= (uint16_t)byte << 8;
  for (uint8_t i = 0; i < 8; ++i) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  return crc;
}

uint16_t crc16_ccitt_false(const uint8_t *data, size_t len) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < len; ++i) crc = crc16_update(crc, data[i]);
  return crc;
}

LinkInput LinkSplitter::feed(uint8_t b, uint8_t *rt) {
  if (delivered_) {
    delivered_ = false;
    len_ = 0;
  }
  if (link_is_realtime(b)) {
    *rt = b;
    if (b == RT_STOP) {  // Ctrl-X also abandons the half-received line
      len_ = 0;
      overlong_ = false;
      overrun_ = false;
    }
    return LI_REALTIME;
  }
  if (b == '\r') return LI_NONE;
  if (b == '\n') {
    LinkInput r = overrun_ ? LI_OVERRUN : overlong_ ? LI_OVERLONG : len_ ? LI_LINE : LI_NONE;
    overlong_ = false;
    overrun_ = false;
    if (r == LI_LINE)
      delivered_ = true;
    else
      len_ = 0;
    return r;
  }
  if (overrun_) return LI_NONE;
  if (len_ < LINK_MAX_BODY && !overlong_) {
    buf_[len_++] = b;
  } else {
    overlong_ = true;
    len_ = 0;
  }
  return LI_NONE;
}

static int hex_val(uint8_t c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

static bool body_char_ok(uint8_t c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' ||
         c == ',' || c == '.' || c == '=' || c == '-' || c == ' ';
}

static bool word_char(char c) { return (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_'; }

static bool value_char(char c) { return word_char(c) || c == ',' || c == '.' || c == '-'; }

// [A-Z0-9_]+(=[A-Z0-9_,.-]*)?
static bool arg_grammar_ok(const char *s, uint8_t len) {
  uint8_t i = 0;
  while (i < len && word_char(s[i])) ++i;
  if (i == 0) return false;
  if (i == len) return true;
  if (s[i] != '=') return false;
  for (++i; i < len; ++i)
    if (!value_char(s[i])) return false;
  return true;
}

enum : uint8_t { MAX_TOKENS = 30 };

void link_parse_line(const uint8_t *line, size_t len, ParsedLine *out) {
  out->code = E_OK;
  out->id = 0;
  out->norm[0] = '\0';
  // Drop CRs into a local copy; a line too long to hold is E2 anyway.
  char body[LINK_MAX_BODY];
  uint8_t n = 0;
  for (size_t i = 0; i < len; ++i) {
    if (line[i] == '\r') continue;
    if (n == LINK_MAX_BODY) {
      out->code = E_TOO_LONG;
      return;
    }
    body[n++] = (char)line[i];
  }
  for (uint8_t i = 0; i < n; ++i) {
    uint8_t c = (uint8_t)body[i];
    if (c < 0x20 || c > 0x7E || link_is_realtime(c)) {
      out->code = E_MALFORMED;
      return;
    }
  }
  uint8_t blen = 0;
  while (blen < n && body[blen] != '*') ++blen;
  if (blen < n) {
    uint8_t clen = (uint8_t)(n - blen - 1);
    int h[4];
    bool ok = clen == 4;
    for (uint8_t i = 0; ok && i < 4; ++i) {
      h[i] = hex_val((uint8_t)body[blen + 1 + i]);
      ok = h[i] >= 0;
    }
    if (!ok) {
      out->code = E_MALFORMED;
      return;
    }
    uint16_t want = (uint16_t)((h[0] << 12) | (h[1] << 8) | (h[2] << 4) | h[3]);
    if (crc16_ccitt_false((const uint8_t *)body, blen) != want) {
      out->code = E_CRC;
      return;
    }
  }
  for (uint8_t i = 0; i < blen; ++i) {
    if (!body_char_ok((uint8_t)body[i])) {
      out->code = E_MALFORMED;
      return;
    }
    if (body[i] >= 'a' && body[i] <= 'z') body[i] = (char)(body[i] - 'a' + 'A');
  }
  const char *tok[MAX_TOKENS];
  uint8_t tlen[MAX_TOKENS];
  uint8_t nt = 0;
  for (uint8_t i = 0; i < blen;) {
    while (i < blen && body[i] == ' ') ++i;
    if (i == blen) break;
    uint8_t start = i;
    while (i < blen && body[i] != ' ') ++i;
    tok[nt] = body + start;  // at most 30 tokens fit in 59 bytes
    tlen[nt++] = (uint8_t)(i - start);
  }
  uint8_t t0 = 0;
  if (nt > 0 && tok[0][0] == 'N') {
    // N[1-9][0-9]{0,4}, at most 65535
    uint8_t l = tlen[0];
    bool ok = l >= 2 && l <= 6 && tok[0][1] >= '1' && tok[0][1] <= '9';
    uint32_t id = 0;
    for (uint8_t i = 1; ok && i < l; ++i) {
      ok = tok[0][i] >= '0' && tok[0][i] <= '9';
      id = id * 10 + (uint32_t)(tok[0][i] - '0');
    }
    // A line with an id must carry a CRC: a '*' lost on the wire would
    // otherwise merge the CRC digits into the last value.
    if (!ok || id > 65535 || blen == n) {
      out->code = E_MALFORMED;
      return;
    }
    out->id = (uint16_t)id;
    t0 = 1;
  }
  if (nt == t0) {
    out->code = E_MALFORMED;
    out->id = 0;
    return;
  }
  for (uint8_t i = 0; i < tlen[t0]; ++i) {
    if (!word_char(tok[t0][i])) {
      out->code = E_MALFORMED;
      out->id = 0;
      return;
    }
  }
  for (uint8_t t = (uint8_t)(t0 + 1); t < nt; ++t) {
    if (!arg_grammar_ok(tok[t], tlen[t])) {
      out->code = E_MALFORMED;
      out->id = 0;
      return;
    }
  }
  uint8_t p = 0;
  for (uint8_t t = t0; t < nt; ++t) {
    if (t > t0) out->norm[p++] = ' ';
    for (uint8_t i = 0; i < tlen[t]; ++i) out->norm[p++] = tok[t][i];
  }
  out->norm[p] = '\0';
  out->req.id = out->id;
  Verb v = cmd_find_verb(tok[t0], tlen[t0]);
  if (v == V_COUNT) {
    out->code = E_UNKNOWN_CMD;
    return;
  }
  out->code = cmd_check(v, tok + t0 + 1, tlen + t0 + 1, (uint8_t)(nt - t0 - 1), &out->req);
}
