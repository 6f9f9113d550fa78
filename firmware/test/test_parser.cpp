// test_parser.cpp: the firmware's host-line parser against the conformance
// vectors of protocol/vectors (the same files the Python codec is tested
// with), plus the stream splitter and the device-line writer.
#include <doctest/doctest.h>

#include <string>

#include "config.h"
#include "link_format.h"
#include "link_parse.h"
#include "vectors.h"

static ParsedLine parse(const std::string &s) {
  ParsedLine p;
  link_parse_line((const uint8_t *)s.data(), s.size(), &p);
  return p;
}

static std::string verdict(const ParsedLine &p) {
  return p.code == E_OK ? std::string("OK") : "E" + std::to_string(p.code);
}

TEST_CASE("crc.tsv: CRC-16/CCITT-FALSE of every vector") {
  auto rows = vec_read("crc.tsv");
  REQUIRE(rows.size() >= 5);
  for (auto &r : rows) {
    std::string in = vec_unescape(r[0]);
    char hex[5];
    std::snprintf(hex, sizeof hex, "%04X", crc16_ccitt_false((const uint8_t *)in.data(), in.size()));
    CHECK_MESSAGE(r[1] == hex, "input: " << r[0]);
  }
}

TEST_CASE("host_lines.tsv: verdict, id, verb and normalised args of every vector") {
  config_reset();
  auto rows = vec_read("host_lines.tsv");
  REQUIRE(rows.size() >= 100);
  for (auto &r : rows) {
    REQUIRE(r.size() == 5);
    ParsedLine p = parse(vec_unescape(r[0]));
    CHECK_MESSAGE(verdict(p) == r[1], "line: " << r[0]);
    CHECK_MESSAGE(std::to_string(p.id) == r[2], "line: " << r[0]);
    if (p.code == E_OK) {
      CHECK_MESSAGE(std::string(cmd_spec(p.req.verb).verb) == r[3], "line: " << r[0]);
      std::string norm = p.norm;
      size_t sp = norm.find(' ');
      std::string args = sp == std::string::npos ? "-" : norm.substr(sp + 1);
      CHECK_MESSAGE(args == r[4], "line: " << r[0]);
    }
  }
}

TEST_CASE("parsed values: units and defaults") {
  config_reset();
  ParsedLine p = parse("POL A=45.5");
  REQUIRE(p.code == E_OK);
  CHECK(p.req.val[0] == 45500);
  p = parse("TRIG C=4");
  REQUIRE(p.code == E_OK);
  CHECK(p.req.val[1] == 100);
  p = parse("HOME");
  REQUIRE(p.code == E_OK);
  CHECK(p.req.val[0] == (AXIS_BIT_X | AXIS_BIT_Y | AXIS_BIT_P));
  p = parse("seq shut c=4 d=250");
  REQUIRE(p.code == E_OK);
  CHECK(p.req.op == OP_SHUT);
  CHECK(p.req.val[0] == 4);
  CHECK(p.req.val[1] == 250);
  p = parse("CFG K=SHUT_MAX V=600001");
  CHECK(p.code == E_BAD_VALUE);
  p = parse("MOVE X=99999999999999999999");
  CHECK(p.code == E_BAD_VALUE);
}

static std::string feed_all(LinkSplitter &s, const std::string &bytes, std::string *rts) {
  std::string got;
  for (unsigned char b : bytes) {
    uint8_t rt = 0;
    LinkInput in = s.feed(b, &rt);
    if (in == LI_REALTIME) *rts += (char)rt;
    if (in == LI_LINE) got += "L:" + std::string((const char *)s.line(), s.length()) + "|";
    if (in == LI_OVERLONG) got += "E2|";
    if (in == LI_OVERRUN) got += "E15|";
  }
  return got;
}

TEST_CASE("splitter: real-time bytes pulled out mid-line, CR dropped, empty lines ignored") {
  LinkSplitter s;
  std::string rts;
  CHECK(feed_all(s, "N1 PI?NG\r\n\n\r\nN2 ST!ATUS\n", &rts) == "L:N1 PING|L:N2 STATUS|");
  CHECK(rts == "?!");
}

TEST_CASE("splitter: Ctrl-X abandons the half line; over-long lines give one E2 at their LF") {
  LinkSplitter s;
  std::string rts;
  CHECK(feed_all(s, "N1 MO\x18PING\n", &rts) == "L:PING|");
  std::string longline(59, 'A');
  CHECK(feed_all(s, longline + "\n", &rts) == "L:" + longline + "|");
  CHECK(feed_all(s, longline + "B\nPING\n", &rts) == "E2|L:PING|");
  CHECK(s.pending() == 4);
}

TEST_CASE("splitter: an overrun voids the line being received") {
  LinkSplitter s;
  std::string rts;
  feed_all(s, "N5 MOVE X=", &rts);
  s.mark_overrun();
  CHECK(feed_all(s, "100\nPING\n", &rts) == "E15|L:PING|");
}

TEST_CASE("device lines: CRC over the body, no line above 240 bytes") {
  LineWriter w;
  w.token("ok");
  w.tagged('N', 1);
  w.key_u64("t", 18446744073709551615ULL);
  w.key_i32("x", -12);
  w.finish();
  std::string line(w.data(), w.length());
  CHECK(line.substr(0, line.find('*')) == "ok N1 t=18446744073709551615 x=-12");
  std::string body = line.substr(0, line.find('*'));
  char hex[6];
  std::snprintf(hex, sizeof hex, "*%04X", crc16_ccitt_false((const uint8_t *)body.data(), body.size()));
  CHECK(line == body + hex + "\n");
  LineWriter big;
  big.token("ev");
  for (int i = 0; i < 100; ++i) big.key_u32("k", 123456);
  big.finish();
  CHECK(big.truncated());
  CHECK(big.length() <= LINK_MAX_DEVICE_LINE);
  CHECK(big.data()[big.length() - 1] == '\n');
}
