// polarizer.h: the gloss camera's rotating polarizer (PROTOCOL.md 7.1).
// Degrees in (as mdeg), mdeg out; 9600 steps/rev; turns at up to 180 deg/s
// with 720 deg/s^2; homes at 90 deg/s in the increasing direction, and its 0
// is the first step (after the start) at which the index fires. Every turn ends going up: a
// turn down first goes 2 deg (53 steps) below the target (backlash).
//
// All functions run in the loop.
#pragma once
#include <stdint.h>

#include "proto_codes.h"

void polarizer_init();
ErrCode polarizer_turn(int32_t mdeg);  // E10 when not homed
void polarizer_home();
// E_OK while running or done; E13 when homing failed.
ErrCode polarizer_poll();
bool polarizer_busy();
bool polarizer_homing();
bool polarizer_homed();
int32_t polarizer_mdeg();
