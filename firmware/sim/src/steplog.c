// steplog.c: step-pulse edge counting and timing.
#include "steplog.h"

#include <string.h>

void steplog_init(steplog_t *s)
{
	memset(s, 0, sizeof(*s));
	steplog_clear_stats(s);
}

void steplog_clear_stats(steplog_t *s)
{
	s->n_edges = 0;
	s->min_high = s->min_low = s->min_setup = UINT64_MAX;
	s->ring_head = s->ring_read = 0;
}

int steplog_step_pin(steplog_t *s, int level, uint64_t cycle)
{
	int prev = s->step_level;
	s->step_level = level;
	if (!s->step_seen) {
		s->step_seen = 1;
		return 0;
	}
	if (level == prev)
		return 0;
	if (!level) {
		if (s->t_rise && cycle - s->t_rise < s->min_high)
			s->min_high = cycle - s->t_rise;
		s->t_fall = cycle;
		return 0;
	}
	if (s->t_fall && s->n_edges && cycle - s->t_fall < s->min_low)
		s->min_low = cycle - s->t_fall;
	if (s->dir_changed && cycle - s->t_dir < s->min_setup)
		s->min_setup = cycle - s->t_dir;
	s->dir_changed = 0;
	s->t_rise = cycle;
	s->ring[s->ring_head % STEPLOG_RING] = cycle;
	s->ring_head++;
	s->n_edges++;
	if (s->dir_level) {
		s->pos++;
		return 1;
	}
	s->neg++;
	return -1;
}

void steplog_dir_pin(steplog_t *s, int level, uint64_t cycle)
{
	int prev = s->dir_level;
	s->dir_level = level;
	if (!s->dir_seen) {
		s->dir_seen = 1;
		return;
	}
	if (level != prev) {
		s->t_dir = cycle;
		s->dir_changed = 1;
	}
}
