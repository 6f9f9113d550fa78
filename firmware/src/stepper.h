// stepper.h: the three step generators, one 16-bit timer each (Timer1 X,
// Timer3 Y, Timer5 polarizer; CTC mode, 2 MHz). Each compare ISR makes one
// step by a direct port write and loads the next interval from
// profile_interval (motion_plan.h), so the step count is exact.
//
// The ISRs also watch the switches: in the seek modes an axis stops on the
// step at which its switch (X/Y min, polarizer index) changes; in normal
// mode a guarded X/Y axis that finds its min switch closed above position 0
// halts every axis and records a hard limit for safety_poll.
//
// stepper_halt_all_isr may be called from any ISR; the rest from the loop.
#pragma once
#include <stdint.h>

#include "motion_plan.h"

enum AxisId : uint8_t { AX_X, AX_Y, AX_P, AX_COUNT };

enum StepMode : uint8_t {
  SM_NORMAL,          // run the profile to its end
  SM_UNTIL_CLOSED,    // stop on the step at which the switch reads closed/active
  SM_UNTIL_OPEN,      // stop on the step at which the switch reads open/inactive
};

enum StepEnd : uint8_t { SE_NONE, SE_DONE, SE_SWITCH, SE_HALTED };

void stepper_init();
// Starts a move of p.n steps in direction dir (+1/-1). The axis must be idle.
void stepper_start(AxisId ax, int8_t dir, const AxisProfile &p, StepMode mode);
bool stepper_busy(AxisId ax);
// Why the last move ended (SE_NONE while running).
StepEnd stepper_end(AxisId ax);
int32_t stepper_pos(AxisId ax);
void stepper_set_pos(AxisId ax, int32_t steps);
// Decelerates to rest from the present speed (same profile, shortened).
void stepper_decel(AxisId ax);
void stepper_halt(AxisId ax);
void stepper_halt_all_isr();
// Hard-limit guard of X/Y (on once the axis is homed).
void stepper_guard(AxisId ax, bool on);
// 'X' or 'Y' if a hard limit was hit since the last call, else 0.
char stepper_take_limit_hit();
// True if the axis's switch reads closed (min switch) or active (index).
bool stepper_switch(AxisId ax);
// Stepper driver enable lines (LOW = enabled).
void stepper_enable(bool on);
