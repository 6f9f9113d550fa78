// lights.h: LED panel (PWM on D8, Timer4/OC4C), projector output, and the
// shutter and trigger lines of the three cameras (PROTOCOL.md 7.2).
//
// Every change sends its event (LIGHT for LED/PROJ and forced camera-off,
// SHUT/TRIG for normal camera edges). Every light has a maximum on-time
// (CFG led_max, proj_max, shut_max) enforced by lights_poll. Hold switches
// everything off and resume restores what was set. Registered with safety.
//
// lights_kill_isr is for the e-stop ISR; everything else is loop context.
#pragma once
#include <stdint.h>

enum LightWhy : uint8_t { WHY_CMD, WHY_SEQ, WHY_TIMEOUT, WHY_STOP, WHY_HOLD, WHY_RESUME, WHY_HB, WHY_ESTOP };

void lights_init();
void lights_set_led(uint8_t level, LightWhy why);
void lights_set_proj(bool on, LightWhy why);
// Opens/closes the shutter (or trigger) lines of the cameras in mask;
// returns the firmware time of the edge (the t= of its SHUT/TRIG event).
uint64_t lights_shutter(uint8_t mask, bool on);
uint64_t lights_trigger(uint8_t mask, bool on);
void lights_all_off(LightWhy why);
void lights_poll();
uint8_t lights_led();
bool lights_proj();
uint8_t lights_shutters();  // mask of open shutters
uint8_t lights_triggers();
// Cumulative on-times since boot, us (LED counts any level > 0).
uint64_t lights_led_on_us();
uint64_t lights_proj_on_us();
void lights_kill_isr();
