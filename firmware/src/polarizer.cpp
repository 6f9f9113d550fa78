// polarizer.cpp: polarizer turns and index homing (see polarizer.h).
#include "polarizer.h"

#include "safety.h"
#include "stepper.h"

static const uint32_t kTurnSteps = 4800;      // 180 deg/s
static const uint32_t kAccelSteps = 19200;    // 720 deg/s^2
static const uint32_t kHomeSteps = 2400;      // 90 deg/s
static const uint32_t kHomeTravel = POL_STEPS_PER_REV + POL_STEPS_PER_REV / 20;  // one turn + 5 %

enum PolPhase : uint8_t { PP_IDLE, PP_TO_WAYPOINT, PP_TO_TARGET, PP_HOME_SEEK, PP_STOPPING };

static PolPhase phase;
static bool homed, held, resume_pending;
static int32_t target;  // steps
static ErrCode result;

static void go_to(int32_t steps, PolPhase ph) {
  phase = ph;
  int32_t d = steps - stepper_pos(AX_P);
  if (d == 0) return;
  AxisProfile p;
  profile_setup(&p, (uint32_t)(d < 0 ? -d : d), 1, 1, kTurnSteps, kAccelSteps);
  stepper_start(AX_P, d > 0 ? 1 : -1, p, SM_NORMAL);
}

static void seek(StepMode mode, PolPhase ph) {
  phase = ph;
  AxisProfile p;
  profile_setup(&p, kHomeTravel, 1, 1, kHomeSteps, kAccelSteps);
  stepper_start(AX_P, 1, p, mode);
}

static void plan_turn() {
  int32_t wp = pol_first_waypoint(stepper_pos(AX_P), target);
  if (wp != target)
    go_to(wp, PP_TO_WAYPOINT);
  else
    go_to(target, PP_TO_TARGET);
}

ErrCode polarizer_turn(int32_t mdeg) {
  if (!homed) return E_NOT_HOMED;
  target = mdeg_to_steps(mdeg);
  held = resume_pending = false;
  result = E_OK;
  plan_turn();
  return E_OK;
}

void polarizer_home() {
  homed = false;
  held = resume_pending = false;
  result = E_OK;
  // Turning up, 0 is the first step after the start at which the index
  // fires (if it starts on the index, that is the next step).
  seek(SM_UNTIL_CLOSED, PP_HOME_SEEK);
}

ErrCode polarizer_poll() {
  if (phase == PP_IDLE || stepper_busy(AX_P) || held) return E_OK;
  if (resume_pending) {
    resume_pending = false;
    if (phase == PP_TO_WAYPOINT || phase == PP_TO_TARGET)
      plan_turn();
    else
      polarizer_home();
    return E_OK;
  }
  StepEnd end = stepper_end(AX_P);
  switch (phase) {
    case PP_TO_WAYPOINT:
      go_to(target, PP_TO_TARGET);
      break;
    case PP_HOME_SEEK:
      phase = PP_IDLE;
      if (end == SE_SWITCH) {
        stepper_set_pos(AX_P, 0);
        homed = true;
      } else {
        result = E_HOMING_FAILED;
      }
      break;
    default:
      phase = PP_IDLE;
      break;
  }
  // A finished turn that did not move (target == position) ends here too.
  if (phase == PP_TO_TARGET && !stepper_busy(AX_P)) phase = PP_IDLE;
  ErrCode r = result;
  if (phase == PP_IDLE) result = E_OK;
  return r;
}

bool polarizer_busy() { return phase != PP_IDLE; }
bool polarizer_homing() { return phase == PP_HOME_SEEK; }
bool polarizer_homed() { return homed; }
int32_t polarizer_mdeg() { return steps_to_mdeg(stepper_pos(AX_P)); }

static void on_stop(StopReason why) {
  held = resume_pending = false;
  if (why == STOP_ESTOP || why == STOP_LIMIT) {
    stepper_halt(AX_P);
    phase = PP_IDLE;
  } else {
    stepper_decel(AX_P);
    phase = stepper_busy(AX_P) ? PP_STOPPING : PP_IDLE;
  }
  if (why == STOP_ESTOP) homed = false;
  if (phase == PP_HOME_SEEK) phase = PP_STOPPING;
}

static void on_hold() {
  if (phase == PP_IDLE || phase == PP_STOPPING) return;
  held = true;
  stepper_decel(AX_P);
}

static void on_resume() {
  if (!held) return;
  held = false;
  resume_pending = true;
}

static const SafetyHooks kHooks = {on_stop, on_hold, on_resume};

void polarizer_init() { safety_register(&kHooks); }
