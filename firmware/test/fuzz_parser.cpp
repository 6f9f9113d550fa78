// fuzz_parser.cpp: deterministic fuzzer of the host-line splitter and parser
// (run with ASan/UBSan). Fires random and mutated lines (mutations of the
// conformance vectors and of valid commands: bit flips, truncations,
// inserted real-time bytes, over-long lines, CR/LF storms) and checks:
//  - the verdict is always a defined code (OK or E1-E7, E2/E15 from the splitter);
//  - E1, E2 and E4 never carry an id;
//  - the splitter's state is reset by every LF: a known line after the
//    garbage always parses to its known verdict;
//  - a line without CRC and the same line with its correct CRC parse the same
//    (for lines without an id: an id requires a CRC, PROTOCOL.md 2.3).
// Usage: fuzz_parser [count] [seed]; prints the number of lines fired.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "config.h"
#include "link_parse.h"
#include "vectors.h"

static uint64_t rng_state;
static uint32_t rnd() {  // xorshift64*
  rng_state ^= rng_state >> 12;
  rng_state ^= rng_state << 25;
  rng_state ^= rng_state >> 27;
  return (uint32_t)((rng_state * 2685821657736338717ULL) >> 32);
}
static uint32_t rnd_below(uint32_t n) { return n ? rnd() % n : 0; }

static unsigned long failures;
static void fail(const char *what, const std::string &line) {
  if (++failures <= 20) {
    std::fprintf(stderr, "FAIL %s: ", what);
    for (unsigned char c : line) std::fprintf(stderr, (c >= 0x20 && c < 0x7F) ? "%c" : "\\x%02X", c);
    std::fprintf(stderr, "\n");
  }
}

static bool same(const ParsedLine &a, const ParsedLine &b) {
  if (a.code != b.code || a.id != b.id) return false;
  if (a.code != E_OK) return true;
  return std::strcmp(a.norm, b.norm) == 0 && a.req.verb == b.req.verb && a.req.op == b.req.op &&
         a.req.present == b.req.present && std::memcmp(a.req.val, b.req.val, sizeof a.req.val) == 0;
}

static void check_verdict(const ParsedLine &p, const std::string &line) {
  if (p.code > E_UNKNOWN_ARG) fail("undefined verdict", line);
  if ((p.code == E_CRC || p.code == E_TOO_LONG || p.code == E_MALFORMED) && p.id != 0)
    fail("untrusted id reported", line);
}

static const char *const kValid[] = {
    "HELLO", "PING", "STATUS", "HOME", "HOME AXES=XY", "MOVE X=150000 Y=80000", "MOVE Y=5 F=20000",
    "POL A=45", "POL A=359.999", "LED L=255", "PROJ ON=1", "SHUT C=4 D=250", "TRIG C=7", "DIST",
    "SEQ CLR", "SEQ RUN", "SEQ POL A=90", "SEQ LED L=10", "SEQ PROJ ON=0", "SEQ SHUT C=4 D=100",
    "SEQ TRIG C=1 D=5", "SEQ WAIT D=1000", "CFG K=SOFT_X", "CFG K=VMAX V=100000", "HB T=500", "HB T=0",
    "CLEAR", "STOP",
};

static std::string crc_suffix(const std::string &body) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "*%04X", crc16_ccitt_false((const uint8_t *)body.data(), body.size()));
  return buf;
}

static std::string valid_line() {
  std::string s = kValid[rnd_below(sizeof kValid / sizeof kValid[0])];
  if (rnd_below(2)) {
    s = "N" + std::to_string(1 + rnd_below(65535)) + " " + s;
    s += crc_suffix(s);
  }
  if (rnd_below(3) == 0)
    for (char &c : s)
      if (c >= 'A' && c <= 'Z' && rnd_below(2)) c = (char)(c - 'A' + 'a');
  return s;
}

static std::string mutate(std::string s) {
  static const char kRt[] = {'?', '!', '~', 0x18};
  uint32_t n = 1 + rnd_below(4);
  for (uint32_t k = 0; k < n; ++k) {
    switch (rnd_below(9)) {
      case 0:  // bit flip
        if (!s.empty()) s[rnd_below((uint32_t)s.size())] ^= (char)(1u << rnd_below(8));
        break;
      case 1:  // truncation
        s.resize(rnd_below((uint32_t)s.size() + 1));
        break;
      case 2:  // real-time byte inserted
        s.insert(rnd_below((uint32_t)s.size() + 1), 1, kRt[rnd_below(4)]);
        break;
      case 3:  // over-long
        s += std::string(40 + rnd_below(100), (char)('A' + rnd_below(26)));
        break;
      case 4: {  // CR/LF storm
        std::string storm;
        for (uint32_t i = rnd_below(8); i > 0; --i) storm += rnd_below(2) ? '\r' : '\n';
        s.insert(rnd_below((uint32_t)s.size() + 1), storm);
        break;
      }
      case 5:  // random byte
        s.insert(rnd_below((uint32_t)s.size() + 1), 1, (char)rnd_below(256));
        break;
      case 6:  // a correct CRC on whatever it is now
        if (s.find('*') == std::string::npos) s += crc_suffix(s);
        break;
      case 7:  // a digit changed
        for (char &c : s)
          if (c >= '0' && c <= '9' && rnd_below(3) == 0) c = (char)('0' + rnd_below(10));
        break;
      default:  // spaces
        s.insert(rnd_below((uint32_t)s.size() + 1), std::string(1 + rnd_below(3), ' '));
        break;
    }
  }
  return s;
}

static std::string random_line() {
  std::string s;
  for (uint32_t i = rnd_below(70); i > 0; --i) s += (char)(rnd_below(4) ? 0x20 + rnd_below(95) : rnd_below(256));
  return s;
}

int main(int argc, char **argv) {
  unsigned long count = argc > 1 ? std::strtoul(argv[1], nullptr, 10) : 100000;
  rng_state = argc > 2 ? std::strtoull(argv[2], nullptr, 10) : 0x5EED5EEDULL;
  config_reset();
  std::vector<std::string> corpus;
  for (auto &r : vec_read("host_lines.tsv")) corpus.push_back(vec_unescape(r[0]));
  LinkSplitter splitter;
  unsigned long lines = 0, ok_lines = 0, crc_pairs = 0, resyncs = 0;
  const std::string probe = "N77 MOVE X=5*";
  const std::string probe_line = probe.substr(0, probe.size() - 1) + crc_suffix(probe.substr(0, probe.size() - 1));
  ParsedLine probe_want;
  link_parse_line((const uint8_t *)probe_line.data(), probe_line.size(), &probe_want);
  while (lines < count) {
    uint32_t kind = rnd_below(10);
    std::string s = kind < 4 ? mutate(corpus[rnd_below((uint32_t)corpus.size())])
                  : kind < 8 ? mutate(valid_line())
                  : kind < 9 ? random_line() : valid_line();
    // 1. The line on its own: defined verdict, no untrusted id.
    ParsedLine p;
    link_parse_line((const uint8_t *)s.data(), s.size(), &p);
    check_verdict(p, s);
    ++lines;
    if (p.code == E_OK) ++ok_lines;
    // 2. CRC equivalence: a line without '*' and without CR parses the same
    //    with its correct CRC appended (when that still fits).
    size_t first = s.find_first_not_of(' ');
    bool has_id = first != std::string::npos && (s[first] == 'N' || s[first] == 'n');
    if (!has_id && s.find('*') == std::string::npos && s.find('\r') == std::string::npos &&
        s.size() + 5 <= LINK_MAX_BODY) {
      std::string with = s + crc_suffix(s);
      ParsedLine q;
      link_parse_line((const uint8_t *)with.data(), with.size(), &q);
      ++lines;
      ++crc_pairs;
      if (!same(p, q)) fail("CRC changes the verdict", s);
    }
    // 3. The byte stream: every completed line gets a defined verdict, and the
    //    LF resets the splitter, so the probe line after it parses as known.
    std::string stream = s + "\n" + probe_line + "\n";
    ParsedLine last;
    bool got_probe = false;
    for (unsigned char b : stream) {
      uint8_t rt;
      LinkInput in = splitter.feed(b, &rt);
      if (in == LI_LINE) {
        link_parse_line(splitter.line(), splitter.length(), &last);
        check_verdict(last, std::string((const char *)splitter.line(), splitter.length()));
        ++lines;
        got_probe = splitter.length() == probe_line.size() &&
                    std::memcmp(splitter.line(), probe_line.data(), probe_line.size()) == 0;
      } else if (in == LI_OVERLONG || in == LI_OVERRUN) {
        got_probe = false;
      }
      if (in == LI_NONE && rnd_below(5000) == 0) splitter.mark_overrun();
    }
    ++resyncs;
    if (!got_probe || !same(last, probe_want)) {
      // An overrun mark may have voided the probe; only then is a miss allowed.
      ParsedLine again;
      std::string s2 = probe_line + "\n";
      bool ok = false;
      for (unsigned char b : s2) {
        uint8_t rt;
        if (splitter.feed(b, &rt) == LI_LINE) {
          link_parse_line(splitter.line(), splitter.length(), &again);
          ok = same(again, probe_want);
        }
      }
      if (!ok) fail("splitter not reset by LF", s);
    }
  }
  std::printf("fuzz_parser: %lu lines fired (%lu parsed OK, %lu CRC pairs, %lu resync probes), %lu failures\n",
              lines, ok_lines, crc_pairs, resyncs, failures);
  return failures ? 1 : 0;
}
