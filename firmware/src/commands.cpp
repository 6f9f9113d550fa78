// commands.cpp: request handling (see commands.h).
#include "commands.h"

#include <string.h>

#include "boot.h"
#include "clock.h"
#include "config.h"
#include "distance.h"
#include "heartbeat.h"
#include "lights.h"
#include "link.h"
#include "motion.h"
#include "polarizer.h"
#include "safety.h"
#include "sequencer.h"
#include "version.h"

static const uint32_t kKeepaliveUs = 200000;
static const uint8_t PENDING = 0xFF;  // handler result: a long request now runs

struct Running {
  bool active;
  Request req;
  uint64_t next_ka;
  uint64_t deadline;  // SHUT/TRIG end
  uint64_t t0, t1;
  bool homing_p;          // HOME: the polarizer part has started
  bool stopping;          // a stop arrived; the reply follows once all is at rest
  ErrCode stop_code;
  bool stop_line;         // a STOP line waits for its ok after the stopped request
  uint16_t stop_line_id;
};

static Running run;
static uint16_t last_id;
static char last_reply[LINK_MAX_DEVICE_LINE + 1];
static uint8_t last_len;

// ------------------------------------------------------------------ output

static void begin_ok(LineWriter &w, uint16_t id) {
  w.reset();
  w.token("ok");
  w.tagged('N', id);
}

static void send_final(LineWriter &w, uint16_t id, bool remember) {
  link_send(w);
  if (remember && id != 0) {
    last_id = id;
    last_len = w.length();
    memcpy(last_reply, w.data(), last_len);
  }
}

static void send_err(uint16_t id, uint8_t code) {
  LineWriter w;
  w.token("err");
  w.tagged('N', id);
  w.tagged('E', code);
  send_final(w, id, code != E_BUSY);
}

static const char *state_name() {
  if (safety_alarm() != A_NONE) return "ALARM";
  if (safety_held()) return "HOLD";
  if (!run.active) return "IDLE";
  switch (run.req.verb) {
    case V_HOME: return "HOMING";
    case V_MOVE: return "MOVING";
    case V_POL: return "TURNING";
    case V_SEQ: return "SEQUENCE";
    case V_SHUT:
    case V_TRIG: return "EXPOSING";
    default: return "IDLE";
  }
}

static void homed_text(char *out) {
  uint8_t n = 0, h = motion_homed();
  if (h & AXIS_BIT_X) out[n++] = 'X';
  if (h & AXIS_BIT_Y) out[n++] = 'Y';
  if (polarizer_homed()) out[n++] = 'P';
  if (n == 0) out[n++] = '-';
  out[n] = '\0';
}

static void status_fields(LineWriter &w) {
  char homed[4];
  homed_text(homed);
  w.key_str("state", state_name());
  w.key_i32("x", motion_x_um());
  w.key_i32("y", motion_y_um());
  w.key_i32("pol", polarizer_mdeg());
  w.key_str("homed", homed);
  w.key_u32("led", lights_led());
  w.key_u32("proj", lights_proj() ? 1 : 0);
  w.key_u32("cam", lights_shutters());
  w.key_u32("estop", safety_estop_active() ? 1 : 0);
  w.key_u32("alarm", safety_alarm());
  w.key_u32("hb", heartbeat_timeout_ms());
}

static void send_keepalive() {
  LineWriter w;
  w.token("ka");
  w.tagged('N', run.req.id);
  w.key_u64("t", clock_us());
  w.key_str("state", state_name());
  Verb v = run.req.verb;
  if (v == V_HOME || v == V_MOVE) {
    w.key_i32("x", motion_x_um());
    w.key_i32("y", motion_y_um());
  }
  if (v == V_HOME || v == V_POL) w.key_i32("pol", polarizer_mdeg());
  if (v == V_SEQ) w.key_u32("i", sequencer_index());
  link_send(w);
}

// ---------------------------------------------------------------- handlers
// Each writes its reply fields after "ok N<id>" and returns E_OK, an E-code,
// or PENDING when it started a long request.

typedef uint8_t (*Handler)(const Request &r, LineWriter &w);

static uint8_t h_hello(const Request &, LineWriter &w) {
  w.key_str("fw", PAINTSCAN_FW_VERSION);
  w.key_u32("proto", PAINTSCAN_PROTO_VERSION);
  w.key_str("build", PAINTSCAN_BUILD_ID);
  w.key_u32("boot", boot_count());
  w.key_str("reset", boot_reset_cause());
  w.key_str("board", PAINTSCAN_BOARD);
  w.key_str("caps", PAINTSCAN_CAPS);
  char cmds[100];
  uint8_t n = 0;
  for (uint8_t v = 0; v < V_COUNT; ++v) {
    if (v) cmds[n++] = ',';
    for (const char *s = cmd_spec((Verb)v).verb; *s; ++s) cmds[n++] = *s;
  }
  cmds[n] = '\0';
  w.key_str("cmds", cmds);
  return E_OK;
}

static uint8_t h_ping(const Request &, LineWriter &) { return E_OK; }

static uint8_t h_status(const Request &, LineWriter &w) {
  w.key_u64("t", clock_us());  // as in the st line (the twin and the suite agree)
  status_fields(w);
  return E_OK;
}

static uint8_t h_home(const Request &r, LineWriter &) {
  run.homing_p = false;
  uint8_t mask = (uint8_t)r.val[0];
  if (mask & (AXIS_BIT_X | AXIS_BIT_Y)) motion_home(mask);
  return PENDING;
}

static uint8_t h_move(const Request &r, LineWriter &) {
  uint8_t e = motion_move(r.present & 1, r.val[0], r.present & 2, r.val[1], (r.present & 4) ? r.val[2] : 0);
  return e ? e : PENDING;
}

static uint8_t h_pol(const Request &r, LineWriter &) {
  uint8_t e = polarizer_turn(r.val[0]);
  return e ? e : PENDING;
}

static uint8_t h_led(const Request &r, LineWriter &w) {
  lights_set_led((uint8_t)r.val[0], WHY_CMD);
  w.key_u32("led", lights_led());
  return E_OK;
}

static uint8_t h_proj(const Request &r, LineWriter &w) {
  lights_set_proj(r.val[0] != 0, WHY_CMD);
  w.key_u32("proj", lights_proj() ? 1 : 0);
  return E_OK;
}

static uint8_t h_shut(const Request &r, LineWriter &) {
  if (r.val[1] > config_get(CFG_SHUT_MAX)) return E_BAD_VALUE;
  if (r.verb == V_SHUT)
    run.t0 = lights_shutter((uint8_t)r.val[0], true);
  else
    run.t0 = lights_trigger((uint8_t)r.val[0], true);
  run.deadline = run.t0 + (uint64_t)r.val[1] * 1000u;
  return PENDING;
}

static uint8_t h_dist(const Request &, LineWriter &w) {
  uint16_t a1 = distance_raw(0), a2 = distance_raw(1);
  w.key_i32("d1", distance_um_from_raw(a1));
  w.key_i32("d2", distance_um_from_raw(a2));
  w.key_u32("a1", a1);
  w.key_u32("a2", a2);
  return E_OK;
}

static uint8_t h_seq(const Request &r, LineWriter &w) {
  if (r.op == OP_CLR) {
    sequencer_clear();
  } else if (r.op == OP_RUN) {
    uint8_t e = sequencer_run(r.id);
    return e ? e : PENDING;
  } else {
    SeqStep s;
    s.op = r.op;
    s.cam = 0;
    s.value = r.val[0];
    if (r.op == OP_SHUT || r.op == OP_TRIG) {
      s.cam = (uint8_t)r.val[0];
      s.value = r.val[1];
    }
    uint8_t e = sequencer_append(s);
    if (e) return e;
  }
  w.key_u32("n", sequencer_size());
  return E_OK;
}

static uint8_t h_cfg(const Request &r, LineWriter &w) {
  CfgKey k = (CfgKey)r.val[0];
  if (r.present & 2) {
    if (safety_alarm() != A_NONE) return E_ALARM;  // reading only in ALARM
    config_set(k, r.val[1]);
  }
  w.key_str("k", config_spec(k).name);
  w.key_i32("v", config_get(k));
  return E_OK;
}

static uint8_t h_hb(const Request &r, LineWriter &w) {
  heartbeat_arm((uint32_t)r.val[0]);
  w.key_u32("t", heartbeat_timeout_ms());
  return E_OK;
}

static uint8_t h_clear(const Request &, LineWriter &w) {
  uint8_t e = safety_clear();
  if (e) return e;
  w.key_str("state", state_name());
  return E_OK;
}

static uint8_t h_stop(const Request &, LineWriter &w) {
  safety_stop(STOP_REQUEST);
  w.key_str("state", "IDLE");
  return E_OK;
}

// Indexed by Verb: the dispatch table.
static const Handler kHandlers[V_COUNT] = {
    h_hello, h_ping, h_status, h_home, h_move, h_pol,  h_led,   h_proj,
    h_shut,  h_shut, h_dist,   h_seq,  h_cfg,  h_hb,   h_clear, h_stop,
};

// ----------------------------------------------------------- request flow

static bool allowed_in_alarm(Verb v) {
  return v == V_HELLO || v == V_PING || v == V_STATUS || v == V_CFG || v == V_DIST || v == V_CLEAR;
}

static bool refused_in_hold(const Request &r) {
  switch (r.verb) {
    case V_HOME: case V_MOVE: case V_POL: case V_SHUT: case V_TRIG: case V_LED: case V_PROJ:
      return true;
    case V_SEQ:
      return r.op == OP_RUN;
    default:
      return false;
  }
}

static void finish_running(uint8_t code, LineWriter *fields) {
  uint16_t id = run.req.id;
  run.active = false;
  if (code == E_OK) {
    send_final(*fields, id, true);
  } else {
    send_err(id, code);
  }
  if (run.stop_line) {
    run.stop_line = false;
    LineWriter w;
    begin_ok(w, run.stop_line_id);
    w.key_str("state", state_name());
    send_final(w, run.stop_line_id, true);
  }
}

void commands_line(const ParsedLine &p) {
  // Retries: the last completed id gets its reply again; the running one a ka.
  if (p.code != E_TOO_LONG && p.code != E_MALFORMED && p.code != E_CRC && p.id != 0) {
    if (run.active && p.id == run.req.id) {
      send_keepalive();
      return;
    }
    if (p.id == last_id && last_len) {
      link_send_raw(last_reply, last_len);
      return;
    }
  }
  if (p.code != E_OK) {
    send_err(p.id, p.code);
    return;
  }
  const Request &r = p.req;
  if (run.active) {
    if (r.verb == V_STOP && !run.stopping) {
      run.stop_line = true;
      run.stop_line_id = r.id;
      safety_stop(STOP_REQUEST);
    } else if (r.verb == V_STOP) {
      run.stop_line = true;
      run.stop_line_id = r.id;
    } else {
      send_err(r.id, E_BUSY);
    }
    return;
  }
  if (safety_alarm() != A_NONE && !allowed_in_alarm(r.verb)) {
    send_err(r.id, E_ALARM);
    return;
  }
  if (safety_held() && refused_in_hold(r)) {
    send_err(r.id, E_BUSY);
    return;
  }
  LineWriter w;
  begin_ok(w, r.id);
  uint8_t res = kHandlers[r.verb](r, w);
  if (res == PENDING) {
    run.active = true;
    run.req = r;
    run.stopping = false;
    run.stop_line = false;
    run.next_ka = clock_us() + kKeepaliveUs;
    return;
  }
  if (res != E_OK) {
    send_err(r.id, res);
    return;
  }
  send_final(w, r.id, true);
}

void commands_framing_error(ErrCode code) { send_err(0, code); }

void commands_realtime(uint8_t b) {
  if (b == RT_STATUS) {
    LineWriter w;
    w.token("st");
    w.key_u64("t", clock_us());
    status_fields(w);
    link_send(w);
  } else if (b == RT_HOLD) {
    if (safety_held() || safety_alarm() != A_NONE) return;
    safety_hold();  // the lights' HOLD events come first, as in the twin
    LineWriter w;
    link_begin_event(w, "HOLD");
    link_send(w);
  } else if (b == RT_RESUME) {
    if (!safety_held()) return;
    safety_resume();
    LineWriter w;
    link_begin_event(w, "RESUME");
    link_send(w);
  } else if (b == RT_STOP) {
    safety_stop(STOP_REQUEST);
  }
}

static bool at_rest() { return !motion_busy() && !polarizer_busy(); }

// Advances the running long request; sends its final reply when it ends.
static void poll_running() {
  LineWriter w;
  begin_ok(w, run.req.id);
  if (run.stopping) {
    if (at_rest()) finish_running(run.stop_code, nullptr);
    return;
  }
  switch (run.req.verb) {
    case V_HOME: {
      uint8_t e = motion_poll();
      if (e) {
        finish_running(e, nullptr);
        return;
      }
      if (motion_busy()) return;
      if ((run.req.val[0] & AXIS_BIT_P) && !run.homing_p) {
        run.homing_p = true;
        polarizer_home();
      }
      e = polarizer_poll();
      if (e) {
        finish_running(e, nullptr);
        return;
      }
      if (polarizer_busy()) return;
      char homed[4];
      homed_text(homed);
      w.key_i32("x", motion_x_um());
      w.key_i32("y", motion_y_um());
      w.key_i32("pol", polarizer_mdeg());
      w.key_str("homed", homed);
      finish_running(E_OK, &w);
      return;
    }
    case V_MOVE:
      motion_poll();
      if (motion_busy()) return;
      w.key_i32("x", motion_x_um());
      w.key_i32("y", motion_y_um());
      finish_running(E_OK, &w);
      return;
    case V_POL:
      polarizer_poll();
      if (polarizer_busy()) return;
      w.key_i32("pol", polarizer_mdeg());
      finish_running(E_OK, &w);
      return;
    case V_SHUT:
    case V_TRIG: {
      // A hold closes the lines at once (lights) but the request keeps its
      // end time: an interrupted exposure is not resumed.
      if (clock_us() < run.deadline) return;
      uint8_t mask = (uint8_t)run.req.val[0];
      run.t1 = run.req.verb == V_SHUT ? lights_shutter(mask, false) : lights_trigger(mask, false);
      w.key_u32("cam", mask);
      if (run.req.verb == V_SHUT) {
        w.key_u64("t0", run.t0);
        w.key_u64("t1", run.t1);
      }
      finish_running(E_OK, &w);
      return;
    }
    case V_SEQ:
      polarizer_poll();
      if (!sequencer_poll()) return;
      w.key_u32("n", sequencer_size());
      w.key_u32("led_ms", sequencer_led_ms());
      w.key_u32("proj_ms", sequencer_proj_ms());
      finish_running(E_OK, &w);
      return;
    default:
      finish_running(E_OK, &w);
      return;
  }
}

void commands_poll() {
  if (!run.active) {
    // Idle motion still settles or decelerates after a stop.
    motion_poll();
    polarizer_poll();
    return;
  }
  if (run.stopping) {
    motion_poll();
    polarizer_poll();
  }
  poll_running();
  if (run.active) {
    uint64_t now = clock_us();
    if (now >= run.next_ka) {
      run.next_ka = now + kKeepaliveUs;
      send_keepalive();
    }
  }
}

static void on_stop(StopReason why) {
  if (!run.active) return;
  ErrCode code = why == STOP_REQUEST ? E_STOPPED : why == STOP_LIMIT ? E_LIMIT_HIT : E_ALARM;
  if (why == STOP_ESTOP || why == STOP_LIMIT) {
    finish_running(code, nullptr);
  } else {
    run.stopping = true;
    run.stop_code = code;
  }
}

static const SafetyHooks kHooks = {on_stop, nullptr, nullptr};

void commands_init() { safety_register(&kHooks); }
