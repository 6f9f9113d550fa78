// test_seq_logic.cpp: the sequence runner on a simulated firmware clock:
// step order, timestamps, lights off at the end, hold and stop.
#include <doctest/doctest.h>

#include <string>
#include <vector>

#include "seq_logic.h"

// Records every action with the clock time it happened at.
struct Recorder : SeqActions {
  uint64_t now = 0;
  int pol_busy_polls = 0;  // the polarizer reports busy for this many polls
  std::vector<std::string> log;
  void add(const std::string &s) { log.push_back(std::to_string(now) + " " + s); }
  void seq_step_started(uint8_t i, SeqOp op) override { add("STEP " + std::to_string(i) + " " + std::to_string(op)); }
  void seq_pol_start(int32_t mdeg) override {
    add("POL " + std::to_string(mdeg));
    pol_busy_polls = 3;
  }
  bool seq_pol_busy() override { return pol_busy_polls-- > 0; }
  void seq_pol_reached() override { add("POL reached"); }
  void seq_led(uint8_t level) override { add("LED " + std::to_string(level)); }
  void seq_proj(bool on) override { add(std::string("PROJ ") + (on ? "1" : "0")); }
  uint64_t seq_shut(uint8_t mask, bool on) override {
    add("SHUT " + std::to_string(mask) + (on ? " 1" : " 0"));
    return now + edge_cost;
  }
  uint64_t seq_trig(uint8_t mask, bool on) override {
    add("TRIG " + std::to_string(mask) + (on ? " 1" : " 0"));
    return now + edge_cost;
  }
  uint64_t seq_now() override { return now; }
  uint64_t edge_cost = 0;  // us between the poll and the line's edge (events cost time)
  void seq_all_off() override { add("ALL OFF"); }
};

static SeqStep st(SeqOp op, int32_t value, uint8_t cam = 0) {
  SeqStep s;
  s.op = op;
  s.value = value;
  s.cam = cam;
  return s;
}

// Runs to the end, polling every 100 us of simulated time.
static void run_all(SeqRunner &r, Recorder &rec, uint64_t limit_us = 100000000) {
  while (!r.poll(rec.now, rec) && rec.now < limit_us) rec.now += 100;
}

static SeqProgram gloss_program() {
  SeqProgram p;
  p.append(st(OP_POL, 0));
  p.append(st(OP_LED, 200));
  p.append(st(OP_SHUT, 250, 4));
  p.append(st(OP_LED, 0));
  p.append(st(OP_POL, 90000));
  p.append(st(OP_LED, 200));
  p.append(st(OP_SHUT, 250, 4));
  return p;
}

TEST_CASE("gloss sequence: steps in order, exposures exactly D ms, lights off at the end") {
  SeqProgram p = gloss_program();
  SeqRunner r;
  Recorder rec;
  r.start(&p, 0);
  run_all(r, rec);
  // The fake polarizer is busy for 3 polls (300 us) per turn.
  std::vector<std::string> want = {
      "0 STEP 0 3",      "0 POL 0",          "300 POL reached",    "300 STEP 1 4",    "300 LED 200",
      "300 STEP 2 6",    "300 SHUT 4 1",     "250300 SHUT 4 0",    "250300 STEP 3 4", "250300 LED 0",
      "250300 STEP 4 3", "250300 POL 90000", "250600 POL reached", "250600 STEP 5 4", "250600 LED 200",
      "250600 STEP 6 6", "250600 SHUT 4 1",  "500600 SHUT 4 0",    "500600 ALL OFF",
  };
  CHECK(rec.log == want);
  CHECK_FALSE(r.running());
}

TEST_CASE("a timed step lasts D from its edge, not from the poll that started it") {
  SeqProgram p;
  p.append(st(OP_SHUT, 10, 2));
  SeqRunner r;
  Recorder rec;
  rec.edge_cost = 3000;  // the edge happens 3 ms after the poll began
  r.start(&p, 0);
  run_all(r, rec);
  REQUIRE(rec.log.size() == 4);
  CHECK(rec.log[1] == "0 SHUT 2 1");
  CHECK(rec.log[2] == "13000 SHUT 2 0");
}

TEST_CASE("a sequence whose last step leaves a light on still ends with every light off") {
  SeqProgram p;
  p.append(st(OP_PROJ, 1));
  p.append(st(OP_WAIT, 5));
  SeqRunner r;
  Recorder rec;
  r.start(&p, 1000);
  rec.now = 1000;
  run_all(r, rec);
  REQUIRE(rec.log.size() == 4);
  CHECK(rec.log[1] == "1000 PROJ 1");
  CHECK(rec.log[3] == "6000 ALL OFF");
}

TEST_CASE("hold: the running step ends on time, the next one waits for resume") {
  SeqProgram p;
  p.append(st(OP_SHUT, 100, 1));
  p.append(st(OP_LED, 10));
  SeqRunner r;
  Recorder rec;
  r.start(&p, 0);
  CHECK_FALSE(r.poll(0, rec));
  rec.now = 40000;
  r.hold(rec.now);
  for (; rec.now < 540000; rec.now += 1000) CHECK_FALSE(r.poll(rec.now, rec));
  REQUIRE(rec.log.size() == 3);  // STEP 0, SHUT on, SHUT off at its time
  CHECK(rec.log[2] == "100000 SHUT 1 0");
  r.resume(rec.now);
  run_all(r, rec);
  CHECK(rec.log[3] == "540000 STEP 1 4");
  CHECK(rec.log.back() == "540000 ALL OFF");
}

TEST_CASE("abort ends the sequence at once and runs no further step") {
  SeqProgram p = gloss_program();
  SeqRunner r;
  Recorder rec;
  r.start(&p, 0);
  for (int k = 0; k < 10; ++k) {
    r.poll(rec.now, rec);
    rec.now += 100;
  }
  size_t before = rec.log.size();
  r.abort();
  CHECK_FALSE(r.running());
  CHECK(r.poll(rec.now + 1000000, rec));
  CHECK(rec.log.size() == before);
}

TEST_CASE("program: at most 24 steps, longest camera step reported") {
  SeqProgram p;
  for (int i = 0; i < SEQ_MAX_STEPS; ++i) CHECK(p.append(st(OP_TRIG, i + 1, 1)));
  CHECK_FALSE(p.append(st(OP_WAIT, 1)));
  CHECK(p.size() == 24);
  CHECK(p.max_cam_ms() == 24);
  CHECK_FALSE(p.has_pol());
}
