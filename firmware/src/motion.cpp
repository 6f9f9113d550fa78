// motion.cpp: X/Y gantry moves and homing (see motion.h).
#include "motion.h"

#include "clock.h"
#include "cmd_table.h"
#include "config.h"
#include "safety.h"
#include "stepper.h"

static const int32_t kHomeSeekUmS = 50000;
static const int32_t kHomeBackoffUm = 2000;
static const int32_t kHomeApproachUmS = 2000;

enum HomePhase : uint8_t { HP_NONE, HP_CLEAR, HP_SEEK, HP_BACKOFF, HP_APPROACH, HP_DONE, HP_FAILED };

static MotionState state;
static uint8_t homed;
static HomePhase phase[2];
static uint8_t home_mask;
static int32_t target[2];  // steps, of the running move (for resume)
static uint32_t path_v, path_a;
static uint64_t settle_until;
static bool held;
static bool resume_pending;  // resume once the held axes are at rest
static void restart_after_hold();

static uint32_t accel_steps() { return um_rate_to_steps((uint32_t)config_get(CFG_ACCEL)); }

// Starts a straight line from the present position to target[].
static void start_line() {
  int32_t d[2], n[2];
  for (uint8_t k = 0; k < 2; ++k) {
    d[k] = target[k] - stepper_pos((AxisId)k);
    n[k] = d[k] < 0 ? -d[k] : d[k];
  }
  uint32_t path = isqrt64((uint64_t)((int64_t)n[0] * n[0] + (int64_t)n[1] * n[1]));
  if (path == 0) return;
  for (uint8_t k = 0; k < 2; ++k) {
    if (n[k] == 0) continue;
    AxisProfile p;
    uint32_t num = (uint32_t)n[k] > path ? path : (uint32_t)n[k];
    profile_setup(&p, (uint32_t)n[k], num, path, path_v, path_a);
    stepper_start((AxisId)k, d[k] > 0 ? 1 : -1, p, SM_NORMAL);
  }
}

static bool axes_busy() { return stepper_busy(AX_X) || stepper_busy(AX_Y); }

ErrCode motion_move(bool has_x, int32_t x_um, bool has_y, int32_t y_um, int32_t f_um_s) {
  if ((has_x && !(homed & AXIS_BIT_X)) || (has_y && !(homed & AXIS_BIT_Y))) return E_NOT_HOMED;
  if ((has_x && (x_um < 0 || x_um > config_get(CFG_SOFT_X))) ||
      (has_y && (y_um < 0 || y_um > config_get(CFG_SOFT_Y))))
    return E_SOFT_LIMIT;
  int32_t v = config_get(CFG_VMAX);
  if (f_um_s > 0 && f_um_s < v) v = f_um_s;
  path_v = um_rate_to_steps((uint32_t)v);
  path_a = accel_steps();
  target[0] = has_x ? um_to_steps(x_um) : stepper_pos(AX_X);
  target[1] = has_y ? um_to_steps(y_um) : stepper_pos(AX_Y);
  state = MS_MOVING;
  held = false;
  start_line();
  return E_OK;
}

static void single(AxisId ax, int8_t dir, int32_t um, int32_t um_s, StepMode mode) {
  AxisProfile p;
  profile_setup(&p, (uint32_t)um_to_steps(um), 1, 1, um_rate_to_steps((uint32_t)um_s), accel_steps());
  stepper_start(ax, dir, p, mode);
}

static void home_phase(uint8_t k, HomePhase ph) {
  AxisId ax = (AxisId)k;
  phase[k] = ph;
  int32_t travel = config_get(k == 0 ? CFG_SOFT_X : CFG_SOFT_Y);
  switch (ph) {
    case HP_CLEAR:
      single(ax, +1, kHomeBackoffUm, kHomeSeekUmS, SM_NORMAL);  // off the switch first
      break;
    case HP_SEEK:
      single(ax, -1, travel + travel / 20, kHomeSeekUmS, SM_UNTIL_CLOSED);
      break;
    case HP_BACKOFF:
      single(ax, +1, kHomeBackoffUm, kHomeSeekUmS, SM_NORMAL);
      break;
    case HP_APPROACH:
      single(ax, -1, 2 * kHomeBackoffUm, kHomeApproachUmS, SM_UNTIL_CLOSED);
      break;
    default:
      break;
  }
}

void motion_home(uint8_t mask) {
  home_mask = mask & (AXIS_BIT_X | AXIS_BIT_Y);
  state = MS_HOMING;
  held = false;
  for (uint8_t k = 0; k < 2; ++k) {
    phase[k] = HP_NONE;
    if (!(home_mask & (1 << k))) continue;
    homed &= (uint8_t) ~(1 << k);
    stepper_guard((AxisId)k, false);
    home_phase(k, stepper_switch((AxisId)k) ? HP_CLEAR : HP_SEEK);
  }
}

// Next homing phase of axis k once its stepper is idle.
static void home_step(uint8_t k) {
  AxisId ax = (AxisId)k;
  if (phase[k] == HP_NONE || phase[k] == HP_DONE || phase[k] == HP_FAILED || stepper_busy(ax)) return;
  StepEnd end = stepper_end(ax);
  switch (phase[k]) {
    case HP_CLEAR:
      home_phase(k, HP_SEEK);
      break;
    case HP_SEEK:
      if (end == SE_SWITCH)
        home_phase(k, HP_BACKOFF);
      else
        phase[k] = HP_FAILED;
      break;
    case HP_BACKOFF:
      home_phase(k, HP_APPROACH);
      break;
    case HP_APPROACH:
      if (end == SE_SWITCH) {
        stepper_set_pos(ax, 0);
        homed |= (uint8_t)(1 << k);
        stepper_guard(ax, true);
        phase[k] = HP_DONE;
      } else {
        phase[k] = HP_FAILED;
      }
      break;
    default:
      break;
  }
}

ErrCode motion_poll() {
  if (resume_pending) {
    if (axes_busy()) return E_OK;
    restart_after_hold();
  }
  switch (state) {
    case MS_MOVING:
      if (held || axes_busy()) return E_OK;
      settle_until = clock_us() + (uint64_t)config_get(CFG_SETTLE) * 1000u;
      state = MS_SETTLING;
      return E_OK;
    case MS_SETTLING:
      if (clock_us() >= settle_until) state = MS_IDLE;
      return E_OK;
    case MS_HOMING: {
      if (held) return E_OK;
      home_step(0);
      home_step(1);
      bool failed = false, running = false;
      for (uint8_t k = 0; k < 2; ++k) {
        if (phase[k] == HP_FAILED) failed = true;
        if (phase[k] != HP_NONE && phase[k] != HP_DONE && phase[k] != HP_FAILED) running = true;
      }
      if (running) return E_OK;
      state = MS_IDLE;
      return failed ? E_HOMING_FAILED : E_OK;
    }
    case MS_STOPPING:
      if (!axes_busy()) state = MS_IDLE;
      return E_OK;
    case MS_IDLE:
      break;
  }
  return E_OK;
}

bool motion_busy() { return state != MS_IDLE; }
MotionState motion_state() { return state; }
int32_t motion_x_um() { return steps_to_um(stepper_pos(AX_X)); }
int32_t motion_y_um() { return steps_to_um(stepper_pos(AX_Y)); }
uint8_t motion_homed() { return homed; }

void motion_check_limits() {
  for (uint8_t k = 0; k < 2; ++k) {
    AxisId ax = (AxisId)k;
    if ((homed & (1 << k)) && state != MS_HOMING && !stepper_busy(ax) && stepper_switch(ax) &&
        stepper_pos(ax) > 0) {
      homed &= (uint8_t) ~(1 << k);
      stepper_guard(ax, false);
      safety_raise_alarm(A_HARD_LIMIT, k == 0 ? 'X' : 'Y');
      return;
    }
  }
}

static void on_stop(StopReason why) {
  held = false;
  resume_pending = false;
  if (why == STOP_ESTOP || why == STOP_LIMIT) {
    stepper_halt(AX_X);
    stepper_halt(AX_Y);
    state = MS_IDLE;
    // Steps may be lost: the e-stop unhomes every axis; a limit the axis that hit.
    if (why == STOP_ESTOP) homed = 0;
  } else {
    stepper_decel(AX_X);
    stepper_decel(AX_Y);
    state = axes_busy() ? MS_STOPPING : MS_IDLE;
  }
  if (why == STOP_LIMIT) {
    for (uint8_t k = 0; k < 2; ++k) {
      if (stepper_switch((AxisId)k) && stepper_pos((AxisId)k) > 0) {
        homed &= (uint8_t) ~(1 << k);
        stepper_guard((AxisId)k, false);
      }
    }
  }
  for (uint8_t k = 0; k < 2; ++k)
    if (!(homed & (1 << k))) stepper_guard((AxisId)k, false);
}

static void on_hold() {
  if (state != MS_MOVING && state != MS_HOMING) return;
  held = true;
  stepper_decel(AX_X);
  stepper_decel(AX_Y);
}

static void on_resume() {
  if (!held) return;
  held = false;
  resume_pending = true;
}

// Runs the rest of a held operation once the axes are at rest.
static void restart_after_hold() {
  resume_pending = false;
  if (state == MS_MOVING) {
    start_line();  // the rest of the line, re-planned from here
  } else if (state == MS_HOMING) {
    // A held homing phase restarts from its seek: positions are not yet known.
    for (uint8_t k = 0; k < 2; ++k)
      if (phase[k] != HP_NONE && phase[k] != HP_DONE && phase[k] != HP_FAILED)
        home_phase((uint8_t)k, stepper_switch((AxisId)k) ? HP_CLEAR : HP_SEEK);
  }
}

static const SafetyHooks kHooks = {on_stop, on_hold, on_resume};

void motion_init() { safety_register(&kHooks); }
