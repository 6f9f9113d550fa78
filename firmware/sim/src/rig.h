// rig.h: the simulated mechanics and sensors around the ATmega2560.
//
// Everything here is SIMULATED: step pulses on the pins of firmware/src/
// board_pins.h move a modelled carriage (12.5 um per step, 9600 steps per
// polarizer revolution); the carriage closes the min limit switches at or
// below 0 um and drives the polarizer's index sensor; the e-stop and the two
// distance meters are set from the control channel.
#pragma once

#include <stdint.h>

#include "sim_avr.h"
#include "steplog.h"

#define RIG_UM_PER_STEP 12.5
#define RIG_POL_STEPS_PER_REV 9600
#define RIG_INDEX_HALF_WIDTH_DEG 0.1
#define RIG_DIST_MIN_UM 200000.0 // 0 V
#define RIG_DIST_MAX_UM 600000.0 // 5 V

enum { AXIS_X = 0, AXIS_Y = 1, AXIS_POL = 2, AXIS_COUNT = 3 };

typedef struct {
	double start_x_um, start_y_um, start_pol_deg;
	double travel_x_um, travel_y_um; // hard stops at the far end
	double overtravel_um;            // hard stops this far behind the min switch
} rig_config;

typedef struct rig {
	avr_t *avr;
	rig_config cfg;
	steplog_t axis[AXIS_COUNT];
	// Modelled mechanics, in steps from the min switch / the index.
	int64_t pos_steps[2];   // X, Y
	double pol_steps;       // 0 .. 9600, fractional from the start angle
	uint64_t stalled[AXIS_COUNT]; // pulses lost against a hard stop
	// Inputs as the sensors drive them.
	int limit_force[2];     // -1 = mechanical model, 0 = forced open, 1 = forced closed
	int estop_pressed;
	double dist_um[2];
	// Last levels put on the input pins (-1 = never driven).
	int in_level[4];
	uint8_t ext_mask[16], ext_value[16]; // per port letter 'A' + i
} rig_t;

void rig_init(rig_t *r, avr_t *avr, const rig_config *cfg);
// Re-drive every input after the AVR reset cleared its PIN registers.
void rig_after_reset(rig_t *r);
double rig_x_um(const rig_t *r);
double rig_y_um(const rig_t *r);
double rig_pol_deg(const rig_t *r);
int rig_limit_closed(const rig_t *r, int axis);
int rig_index_active(const rig_t *r);
void rig_set_estop(rig_t *r, int pressed);
void rig_force_limit(rig_t *r, int axis, int mode);
void rig_set_distance(rig_t *r, int which, double um);
