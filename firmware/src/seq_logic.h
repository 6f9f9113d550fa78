// seq_logic.h: the SEQ program and its runner on the firmware clock
// (PROTOCOL.md 7.3). Arduino-free: the runner acts through a SeqActions
// interface, so host g++ tests it with a recording fake and the firmware with
// the real lights and polarizer (sequencer.cpp).
//
// All functions are called from the loop; none from an ISR.
#pragma once
#include <stdint.h>

#include "cmd_table.h"

enum : uint8_t { SEQ_MAX_STEPS = 24 };

struct SeqStep {
  SeqOp op;
  uint8_t cam;    // SHUT/TRIG camera mask
  int32_t value;  // POL: mdeg; LED: level; PROJ: 0/1; SHUT/TRIG/WAIT: ms
};

class SeqProgram {
 public:
  SeqProgram() : n_(0) {}
  void clear() { n_ = 0; }
  // Appends a step; false when the program already holds 24.
  bool append(const SeqStep &s);
  uint8_t size() const { return n_; }
  const SeqStep &step(uint8_t i) const { return steps_[i]; }
  bool has_pol() const;
  // Longest SHUT/TRIG duration, ms (0 if none).
  int32_t max_cam_ms() const;

 private:
  SeqStep steps_[SEQ_MAX_STEPS];
  uint8_t n_;
};

class SeqActions {
 public:
  virtual void seq_step_started(uint8_t index, SeqOp op) = 0;  // ev STEP
  virtual void seq_pol_start(int32_t mdeg) = 0;
  virtual bool seq_pol_busy() = 0;
  virtual void seq_pol_reached() = 0;  // ev POL
  virtual void seq_led(uint8_t level) = 0;
  virtual void seq_proj(bool on) = 0;
  // Switch the lines and return the firmware time of the edge, so a timed
  // step lasts exactly D from its real start whatever the events cost.
  virtual uint64_t seq_shut(uint8_t mask, bool on) = 0;
  virtual uint64_t seq_trig(uint8_t mask, bool on) = 0;
  virtual uint64_t seq_now() = 0;
  virtual void seq_all_off() = 0;  // the end of the sequence: every light off
 protected:
  ~SeqActions() {}
};

class SeqRunner {
 public:
  SeqRunner() : prog_(nullptr), running_(false), held_(false), index_(0), phase_(PH_START),
                deadline_(0) {}
  void start(const SeqProgram *prog, uint64_t now_us);
  // Advances the sequence; returns true once it has ended (lights off).
  // Time is read from act.seq_now() (now_us is kept for the call sites).
  bool poll(uint64_t now_us, SeqActions &act);
  // Hold lets the running step end on time but starts no new step until
  // resume (the sequence pauses at its next step boundary).
  void hold(uint64_t now_us);
  void resume(uint64_t now_us);
  // Abandons the sequence (the caller switches the lights off).
  void abort() { running_ = false; }
  bool running() const { return running_; }
  bool held() const { return held_; }
  uint8_t index() const { return index_; }

 private:
  enum Phase : uint8_t { PH_START, PH_POL, PH_TIMED };
  const SeqProgram *prog_;
  bool running_;
  bool held_;
  uint8_t index_;
  Phase phase_;
  uint64_t deadline_;  // end of the running timed step, firmware us
};
