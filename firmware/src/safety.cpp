// safety.cpp: safe stop, hold and alarms (see safety.h).
#include "safety.h"

#include <Arduino.h>

#include "board_pins.h"
#include "heartbeat.h"
#include "lights.h"
#include "link.h"
#include "stepper.h"

enum : uint8_t { MAX_HOOKS = 8 };

static const SafetyHooks *hooks[MAX_HOOKS];
static uint8_t nhooks;
static volatile bool estop_edge;
static AlarmCode alarm_code;
static bool held;

static bool estop_input() { return (ESTOP_PIN_REG & (1 << ESTOP_BIT)) != 0; }  // HIGH = stop

// INT2 (D19): stop motors and lights within microseconds, before the loop
// gets round to the orderly stop.
static void estop_isr() {
  if (!estop_input()) return;
  stepper_halt_all_isr();
  lights_kill_isr();
  estop_edge = true;
}

void safety_register(const SafetyHooks *h) {
  if (nhooks < MAX_HOOKS) hooks[nhooks++] = h;
}

void safety_init() {
  pinMode(PIN_ESTOP, INPUT_PULLUP);  // NC contact to GND; open or cut wire reads HIGH
  pinMode(PIN_STATUS_LED, OUTPUT);
  attachInterrupt(digitalPinToInterrupt(PIN_ESTOP), estop_isr, RISING);
}

void safety_stop(StopReason why) {
  held = false;
  for (uint8_t i = 0; i < nhooks; ++i)
    if (hooks[i]->stop) hooks[i]->stop(why);
}

void safety_hold() {
  held = true;
  for (uint8_t i = 0; i < nhooks; ++i)
    if (hooks[i]->hold) hooks[i]->hold();
}

void safety_resume() {
  held = false;
  for (uint8_t i = 0; i < nhooks; ++i)
    if (hooks[i]->resume) hooks[i]->resume();
}

bool safety_held() { return held; }

void safety_raise_alarm(AlarmCode code, char axis) {
  if (alarm_code != A_NONE && !(code == A_ESTOP && alarm_code != A_ESTOP)) return;
  alarm_code = code;
  digitalWrite(PIN_STATUS_LED, HIGH);
  StopReason why = code == A_ESTOP ? STOP_ESTOP : code == A_HEARTBEAT ? STOP_HEARTBEAT : STOP_LIMIT;
  // The al line goes first; the stop's LIGHT events and the aborted
  // request's err follow it.
  LineWriter w;
  link_begin_alarm(w, code);
  if (code == A_HEARTBEAT) w.key_u32("hb", heartbeat_timeout_ms());
  if (code == A_HARD_LIMIT) {
    char a[2] = {axis, '\0'};
    w.key_str("axis", a);
  }
  link_send(w);
  safety_stop(why);
}

AlarmCode safety_alarm() { return alarm_code; }

bool safety_estop_active() { return estop_input(); }

ErrCode safety_clear() {
  if (alarm_code == A_NONE) return E_OK;
  if (estop_input()) return E_ESTOP_ACTIVE;
  alarm_code = A_NONE;
  digitalWrite(PIN_STATUS_LED, LOW);
  return E_OK;
}

void safety_poll() {
  bool edge = estop_edge;
  estop_edge = false;
  if ((edge || estop_input()) && alarm_code != A_ESTOP) safety_raise_alarm(A_ESTOP, 0);
  char axis = stepper_take_limit_hit();
  if (axis) safety_raise_alarm(A_HARD_LIMIT, axis);
}
