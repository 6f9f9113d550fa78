// safety.h: the one safe-stop path and the alarm state (PROTOCOL.md 3, 9).
//
// Every module that drives an actuator registers a SafetyHooks record at
// init. Ctrl-X/STOP, the e-stop, heartbeat loss and a hard limit all reach
// the actuators only through safety_stop(); hold and resume through
// safety_hold()/safety_resume(). The e-stop input also has an INT2 ISR that
// halts the steppers and drops the light pins at once; the loop then runs
// the full stop (events, alarm, request reply) from safety_poll().
#pragma once
#include <stdint.h>

#include "proto_codes.h"

enum StopReason : uint8_t {
  STOP_REQUEST,    // Ctrl-X or the STOP line: decelerate
  STOP_HEARTBEAT,  // host silent: decelerate, position kept
  STOP_ESTOP,      // e-stop input: halt at once
  STOP_LIMIT,      // hard limit: halt at once
};

struct SafetyHooks {
  void (*stop)(StopReason why);  // loop context
  void (*hold)();                // loop context
  void (*resume)();              // loop context
};

void safety_init();  // after every module registered
void safety_register(const SafetyHooks *hooks);
// Runs every registered stop hook (loop context).
void safety_stop(StopReason why);
void safety_hold();
void safety_resume();
bool safety_held();

// Raises an alarm: stops everything with the matching reason, sends the al
// line (axis 'X'/'Y' for A3, 0 otherwise). In ALARM only an e-stop replaces
// the active alarm; other alarms are dropped.
void safety_raise_alarm(AlarmCode code, char axis);
AlarmCode safety_alarm();
// CLEAR: E_ESTOP_ACTIVE while the input is active, else leaves ALARM.
ErrCode safety_clear();
bool safety_estop_active();
// Loop: e-stop input (edge from the ISR or the level), hard-limit flags.
void safety_poll();
