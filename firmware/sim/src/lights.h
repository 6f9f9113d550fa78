// lights.h: on-intervals of every light output, in simulated cycles.
//
// Sources (firmware/src/board_pins.h): LED panel (PH5, OC4C PWM: the level is
// the duty cycle times 255), projector (PB4), shutters and triggers of the
// three cameras (PH1/PH0, PA1/PA3, PA5/PA7). A light is on while its pin is
// driven high; for the LED while OC4C drives a non-zero duty. A PWM level
// change is recorded when the firmware writes the compare register; the
// output follows within one PWM period, as the hardware double-buffers OCR4C.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "sim_avr.h"

enum {
	LIGHT_LED = 0,
	LIGHT_PROJ,
	LIGHT_SHUT0,
	LIGHT_SHUT1,
	LIGHT_SHUT2,
	LIGHT_TRIG0,
	LIGHT_TRIG1,
	LIGHT_TRIG2,
	LIGHT_COUNT
};

#define LIGHT_OPEN UINT64_MAX

typedef struct {
	uint8_t src;
	uint8_t level;
	uint64_t on_cycle, off_cycle; // off_cycle == LIGHT_OPEN while on
} light_interval;

typedef struct lights {
	avr_t *avr;
	int level[LIGHT_COUNT];
	int64_t open_idx[LIGHT_COUNT]; // index of the open interval, or -1
	light_interval *iv;
	size_t n, cap;
	uint64_t dropped;            // intervals not stored (memory cap)
	int own_write[8];            // hooked registers we must store ourselves
} lights_t;

extern const char *const LIGHT_NAMES[LIGHT_COUNT];

void lights_init(lights_t *l, avr_t *avr);
void lights_free(lights_t *l);
// Re-read every light from the (just reset) registers.
void lights_after_reset(lights_t *l);
