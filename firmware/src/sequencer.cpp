// sequencer.cpp: SEQ glue (see sequencer.h).
#include "sequencer.h"

#include "clock.h"
#include "config.h"
#include "lights.h"
#include "link.h"
#include "polarizer.h"
#include "safety.h"

static const char *const kOpNames[OP_COUNT] = {"", "CLR", "RUN", "POL", "LED", "PROJ", "SHUT", "TRIG", "WAIT"};

class DeviceSeqActions : public SeqActions {
 public:
  uint16_t req;
  void seq_step_started(uint8_t index, SeqOp op) override {
    LineWriter w;
    link_begin_event(w, "STEP");
    w.key_u32("i", index);
    w.key_str("op", kOpNames[op]);
    w.key_u32("req", req);
    link_send(w);
  }
  void seq_pol_start(int32_t mdeg) override { polarizer_turn(mdeg); }
  bool seq_pol_busy() override { return polarizer_busy(); }
  void seq_pol_reached() override {
    LineWriter w;
    link_begin_event(w, "POL");
    w.key_i32("a", polarizer_mdeg());
    link_send(w);
  }
  void seq_led(uint8_t level) override { lights_set_led(level, WHY_SEQ); }
  void seq_proj(bool on) override { lights_set_proj(on, WHY_SEQ); }
  uint64_t seq_shut(uint8_t mask, bool on) override { return lights_shutter(mask, on); }
  uint64_t seq_trig(uint8_t mask, bool on) override { return lights_trigger(mask, on); }
  uint64_t seq_now() override { return clock_us(); }
  void seq_all_off() override { lights_all_off(WHY_SEQ); }
};

static SeqProgram program;
static SeqRunner runner;
static DeviceSeqActions actions;
static uint64_t led0, proj0, led1, proj1;

void sequencer_clear() { program.clear(); }

ErrCode sequencer_append(const SeqStep &s) { return program.append(s) ? E_OK : E_SEQUENCE; }

uint8_t sequencer_size() { return program.size(); }

ErrCode sequencer_run(uint16_t request_id) {
  if (program.size() == 0 || program.max_cam_ms() > config_get(CFG_SHUT_MAX)) return E_SEQUENCE;
  if (program.has_pol() && !polarizer_homed()) return E_NOT_HOMED;
  actions.req = request_id;
  led0 = lights_led_on_us();
  proj0 = lights_proj_on_us();
  runner.start(&program, clock_us());
  return E_OK;
}

bool sequencer_poll() {
  bool done = runner.poll(clock_us(), actions);
  led1 = lights_led_on_us();
  proj1 = lights_proj_on_us();
  return done;
}

bool sequencer_running() { return runner.running(); }
uint8_t sequencer_index() { return runner.index(); }
uint32_t sequencer_led_ms() { return (uint32_t)((led1 - led0) / 1000u); }
uint32_t sequencer_proj_ms() { return (uint32_t)((proj1 - proj0) / 1000u); }

static void on_stop(StopReason) { runner.abort(); }
static void on_hold() { runner.hold(clock_us()); }
static void on_resume() { runner.resume(clock_us()); }

static const SafetyHooks kHooks = {on_stop, on_hold, on_resume};

void sequencer_init() { safety_register(&kHooks); }
