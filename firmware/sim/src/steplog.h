// steplog.h: per-axis log of step-pulse edges in simulated cycles.
//
// Counts every rising edge of a step pin, split by the direction pin's
// level, and keeps the rising-edge times in a ring buffer so that the
// benchmark can check that pulses arrive at the commanded rate. It also keeps
// the shortest high and low pulse widths and the shortest direction-to-step
// setup time, which a real driver (A4988: 1 us high, 1 us low, 200 ns setup)
// needs.
#pragma once

#include <stdint.h>

enum { STEPLOG_RING = 1 << 17 };

typedef struct {
	uint64_t pos, neg;           // rising edges with dir HIGH / LOW, since start
	int step_level, dir_level, en_level;
	int step_seen, dir_seen;     // first notify of a pin is spurious in simavr
	uint64_t t_rise, t_fall, t_dir;
	int dir_changed;             // since the last rising edge
	// Statistics since the last clear.
	uint64_t n_edges;            // rising edges logged (including lost ones)
	uint64_t min_high, min_low, min_setup; // cycles; UINT64_MAX when none
	uint64_t ring[STEPLOG_RING];
	uint64_t ring_head;          // total edges written since clear
	uint64_t ring_read;          // first edge not yet handed out by step_log
} steplog_t;

void steplog_init(steplog_t *s);
void steplog_clear_stats(steplog_t *s);
// Pin events. Each returns +1/-1 for a counted step in that direction, else 0.
int steplog_step_pin(steplog_t *s, int level, uint64_t cycle);
void steplog_dir_pin(steplog_t *s, int level, uint64_t cycle);
