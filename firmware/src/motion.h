// motion.h: the X/Y gantry. Coordinated absolute moves (straight line, path
// speed min(F, vmax), path acceleration accel), homing with back-off and a
// slow re-approach, soft limits [0, soft_x] x [0, soft_y], settle time,
// hold/resume, and the safe-stop hook (PROTOCOL.md 7.1).
//
// Constants (firmware/README.md): 80 steps/mm; homing seeks at 50000 um/s,
// backs off 2000 um and re-approaches at 2000 um/s.
//
// All functions run in the loop.
#pragma once
#include <stdint.h>

#include "proto_codes.h"

enum MotionState : uint8_t { MS_IDLE, MS_MOVING, MS_SETTLING, MS_HOMING, MS_STOPPING };

void motion_init();
// Starts a move; has_x/has_y say which targets were given. Checks E10/E11
// before anything moves.
ErrCode motion_move(bool has_x, int32_t x_um, bool has_y, int32_t y_um, int32_t f_um_s);
// Starts homing of the axes in mask (AXIS_BIT_X | AXIS_BIT_Y).
void motion_home(uint8_t mask);
// Advances the running operation. Returns E_OK while running or when done
// (see motion_busy), or the code it failed with (E13).
ErrCode motion_poll();
bool motion_busy();
MotionState motion_state();
int32_t motion_x_um();
int32_t motion_y_um();
// Homed flags as AXIS_BIT_X | AXIS_BIT_Y.
uint8_t motion_homed();
// Loop check of the min switches of idle homed axes (a hard limit).
void motion_check_limits();
