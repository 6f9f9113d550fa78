// sim.h: the state of one harness instance, shared by main.c and requests.c.
#pragma once

#include <stdint.h>
#include <time.h>

#include "control.h"
#include "lights.h"
#include "rig.h"
#include "sim_avr.h"
#include "pty_bridge.h"

#define PAINTSCAN_SIM_VERSION "1.0.0"

typedef struct sim {
	avr_t *avr;
	pty_bridge pty;
	rig_t rig;
	lights_t lights;
	control_server ctl;
	char pty_path[256];
	char elf_path[512];
	double speed;          // multiple of real time; 0 = as fast as possible
	uint64_t boot_cycle;   // cycle of the last reset
	uint64_t resets;       // resets since start (any cause)
	int quit;
	// Throttle reference: wall time and cycle at which pacing (re)started.
	struct timespec wall0;
	uint64_t cycle0;
	void (*mcu_reset)(struct avr_t *avr); // the core's own reset hook
	// Simulated seconds per wall-clock second over the last half second: below
	// --speed when the host cannot keep up.
	double rate;
	struct timespec rate_wall;
	uint64_t rate_cycle;
} sim_t;

// Control-channel request dispatcher (requests.c); ctx is a sim_t.
void sim_handle_request(void *ctx, const json_obj *req, sbuf *out);
// Hard reset, like the board's reset button (requests.c).
void sim_reset(sim_t *s);
