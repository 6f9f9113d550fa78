// motion_plan.h: trapezoidal step-interval profiles and unit conversions.
// Arduino-free (host g++ tests step counts, shapes and peak rates).
//
// An axis profile of n steps is a pure function of the step index: the
// interval before step i (0-based) is
//     r = min(i + 1, n - i)                       (ramp index: up, then down)
//     c = cmin                              if r >= r_cruise
//     c = clamp(T0 * D(r), cmin, 65535)     otherwise
// with D(r) = sqrt(r) - sqrt(r - 1) from a 1024-entry table (for larger r,
// D(4r) ~ D(r)/2), T0 = F * sqrt(2 / a) and cmin = F / v, F = 2 MHz timer
// ticks. This is the exact time of step r of a constant-acceleration ramp
// from rest (AVR446 / D. Austin, "Generate stepper-motor speed profiles in
// real time", 2005) without its per-step division: the step ISR does one
// 16x16 multiply, so it stays short at 20 kHz. Step counts are exact by
// construction: the ISR makes exactly n steps.
//
// Setup functions run in the loop at the start of a move; profile_interval
// runs in the timer ISRs (stepper.cpp) and in the host tests.
#pragma once
#include <stdint.h>

enum : uint32_t {
  PLAN_TICK_HZ = 2000000,     // timer clock: 16 MHz / 8
  PLAN_MIN_INTERVAL = 100,    // 20 kHz: the fastest step rate the firmware makes
  PLAN_MAX_INTERVAL = 65535,  // 30.5 Hz: the slowest (16-bit timer)
};

struct AxisProfile {
  uint32_t n;         // steps of the move
  uint32_t r_cruise;  // ramp index from which the interval is cmin
  uint16_t k16;       // T0 = k16 / 2^(shift - 16) ticks
  uint8_t shift;
  uint16_t cmin;      // cruise interval, ticks
};

// Profile of n steps for an axis that covers the fraction num/den of a path
// run at path speed v (steps/s) and path acceleration a (steps/s^2).
// num <= den, den > 0; v, a > 0.
void profile_setup(AxisProfile *p, uint32_t n, uint32_t num, uint32_t den, uint32_t v, uint32_t a);

// Interval in ticks before step i (0 <= i < n).
uint16_t profile_interval(const AxisProfile &p, uint32_t i);

// Ramp interval T0 * D(r) in ticks (not clamped), exposed for tests.
uint32_t profile_ramp(const AxisProfile &p, uint32_t r);

// Steps to end with when asked to stop before step i (i steps done): the
// profile then decelerates from its present speed at the same rate.
uint32_t profile_stop_n(const AxisProfile &p, uint32_t i);

uint32_t isqrt64(uint64_t x);

// Units. X/Y: 80 steps/mm (GT2 belt, 20-tooth pulley, 1/16 microsteps).
// Polarizer: 200 steps x 16 microsteps x 3:1 belt = 9600 steps/rev.
enum : int32_t { POL_STEPS_PER_REV = 9600 };
int32_t um_to_steps(int32_t um);       // nearest step (12.5 um)
int32_t steps_to_um(int32_t steps);    // rounded down
int32_t mdeg_to_steps(int32_t mdeg);   // nearest step (37.5 mdeg)
int32_t steps_to_mdeg(int32_t steps);  // rounded down
uint32_t um_rate_to_steps(uint32_t um_per_s);  // um/s (or um/s^2) to steps/s (rounded down)

// Polarizer backlash rule (PROTOCOL.md 7.1): a turn from `from` to `to`
// (steps) ends going up; going down it first goes to to - backlash. Returns
// the first waypoint (== to when the turn goes up or stays).
enum : int32_t { POL_BACKLASH_STEPS = 53 };  // 2 degrees, nearest step
int32_t pol_first_waypoint(int32_t from, int32_t to);
