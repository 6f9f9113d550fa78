// seq_logic.cpp: SEQ program and runner (see seq_logic.h).
#include "seq_logic.h"

bool SeqProgram::append(const SeqStep &s) {
  if (n_ >= SEQ_MAX_STEPS) return false;
  steps_[n_++] = s;
  return true;
}

bool SeqProgram::has_pol() const {
  for (uint8_t i = 0; i < n_; ++i)
    if (steps_[i].op == OP_POL) return true;
  return false;
}

int32_t SeqProgram::max_cam_ms() const {
  int32_t m = 0;
  for (uint8_t i = 0; i < n_; ++i)
    if ((steps_[i].op == OP_SHUT || steps_[i].op == OP_TRIG) && steps_[i].value > m) m = steps_[i].value;
  return m;
}

void SeqRunner::start(const SeqProgram *prog, uint64_t now_us) {
  prog_ = prog;
  running_ = true;
  held_ = false;
  index_ = 0;
  phase_ = PH_START;
  deadline_ = now_us;
}

void SeqRunner::hold(uint64_t) {
  if (!running_ || held_) return;
  held_ = true;
}

void SeqRunner::resume(uint64_t) {
  if (!running_ || !held_) return;
  held_ = false;
}

bool SeqRunner::poll(uint64_t, SeqActions &act) {
  if (!running_) return true;
  // A step that ends lets the next one start in the same pass, so chains of
  // instant steps (LED, PROJ) take no loop passes between them.
  for (;;) {
    // A running step ends on time even when held (its lights are off); a
    // hold only keeps the next step from starting (PROTOCOL.md section 3).
    if (phase_ == PH_POL) {
      if (act.seq_pol_busy()) return false;
      act.seq_pol_reached();
      ++index_;
      phase_ = PH_START;
    } else if (phase_ == PH_TIMED) {
      if (act.seq_now() < deadline_) return false;
      const SeqStep &s = prog_->step(index_);
      if (s.op == OP_SHUT) act.seq_shut(s.cam, false);
      if (s.op == OP_TRIG) act.seq_trig(s.cam, false);
      ++index_;
      phase_ = PH_START;
    }
    if (held_) return false;
    if (index_ >= prog_->size()) {
      act.seq_all_off();
      running_ = false;
      return true;
    }
    const SeqStep &s = prog_->step(index_);
    act.seq_step_started(index_, s.op);
    switch (s.op) {
      case OP_POL:
        act.seq_pol_start(s.value);
        phase_ = PH_POL;
        break;
      case OP_LED:
        act.seq_led((uint8_t)s.value);
        ++index_;
        break;
      case OP_PROJ:
        act.seq_proj(s.value != 0);
        ++index_;
        break;
      case OP_SHUT:
      case OP_TRIG:
      case OP_WAIT:
        {
          uint64_t t0 = s.op == OP_SHUT   ? act.seq_shut(s.cam, true)
                        : s.op == OP_TRIG ? act.seq_trig(s.cam, true)
                                          : act.seq_now();
          deadline_ = t0 + (uint64_t)s.value * 1000u;
        }
        phase_ = PH_TIMED;
        break;
      default:
        ++index_;
        break;
    }
  }
}
