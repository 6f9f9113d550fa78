// requests.c: the control-channel requests of docs/emulator-control.md.
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "sim.h"

static double cycles_to_us(const sim_t *s, uint64_t c)
{
	return (double)c * 1e6 / (double)s->avr->frequency;
}

static uint64_t cycles_to_us_int(const sim_t *s, uint64_t c)
{
	return c / (s->avr->frequency / 1000000u);
}

static void ok_begin(sbuf *out) { sb_puts(out, "{\"ok\":true"); }

static void error_reply(sbuf *out, const char *msg)
{
	sb_puts(out, "{\"ok\":false,\"error\":");
	sb_json_str(out, msg);
	sb_puts(out, "}");
}

static const char *cpu_state_name(int st)
{
	switch (st) {
	case cpu_Running: return "running";
	case cpu_Sleeping: return "sleeping";
	case cpu_Crashed: return "crashed";
	case cpu_Done: return "done";
	default: return "stopped";
	}
}

static void req_hello(sim_t *s, sbuf *out)
{
	ok_begin(out);
	sb_puts(out, ",\"kind\":\"simavr\",\"pty\":");
	sb_json_str(out, s->pty_path);
	sb_puts(out, ",\"version\":\"" PAINTSCAN_SIM_VERSION "\",\"elf\":");
	sb_json_str(out, s->elf_path);
	sb_printf(out, ",\"mcu\":\"atmega2560\",\"f_cpu\":%u,\"speed\":%g,\"cpu\":\"%s\"}",
	          s->avr->frequency, s->speed, cpu_state_name(s->avr->state));
}

static void req_time(sim_t *s, sbuf *out)
{
	uint64_t c = s->avr->cycle;
	ok_begin(out);
	sb_printf(out,
	          ",\"now_us\":%llu,\"emu_us\":%llu,\"cycle\":%llu,\"resets\":%llu,\"rate\":%.3f}",
	          (unsigned long long)cycles_to_us_int(s, c - s->boot_cycle),
	          (unsigned long long)cycles_to_us_int(s, c), (unsigned long long)c,
	          (unsigned long long)s->resets, s->rate);
}

static int want_bool(const json_obj *req, const char *key, int *v, sbuf *out)
{
	const json_field *f = json_get(req, key);
	char msg[96];
	if (!f || f->kind != JV_BOOL) {
		snprintf(msg, sizeof(msg), "'%s' must be true or false", key);
		error_reply(out, msg);
		return -1;
	}
	*v = f->b;
	return 0;
}

static void req_estop(sim_t *s, const json_obj *req, sbuf *out)
{
	int on;
	if (want_bool(req, "on", &on, out))
		return;
	rig_set_estop(&s->rig, on);
	sb_puts(out, "{\"ok\":true}");
}

static void put_axis_steps(sbuf *out, const char *name, const steplog_t *a)
{
	sb_printf(out, ",\"%s\":{\"pos\":%llu,\"neg\":%llu}", name, (unsigned long long)a->pos,
	          (unsigned long long)a->neg);
}

static void req_steps(sim_t *s, sbuf *out)
{
	ok_begin(out);
	put_axis_steps(out, "x", &s->rig.axis[AXIS_X]);
	put_axis_steps(out, "y", &s->rig.axis[AXIS_Y]);
	put_axis_steps(out, "pol", &s->rig.axis[AXIS_POL]);
	sb_puts(out, "}");
}

static void req_carriage(sim_t *s, sbuf *out)
{
	const rig_t *r = &s->rig;
	ok_begin(out);
	sb_printf(out,
	          ",\"x_um\":%.1f,\"y_um\":%.1f,\"pol_deg\":%.4f,\"x_limit\":%s,\"y_limit\":%s,"
	          "\"index\":%s,\"estop\":%s,\"stalled\":{\"x\":%llu,\"y\":%llu}}",
	          rig_x_um(r), rig_y_um(r), rig_pol_deg(r),
	          rig_limit_closed(r, AXIS_X) ? "true" : "false",
	          rig_limit_closed(r, AXIS_Y) ? "true" : "false", rig_index_active(r) ? "true" : "false",
	          r->estop_pressed ? "true" : "false", (unsigned long long)r->stalled[AXIS_X],
	          (unsigned long long)r->stalled[AXIS_Y]);
}

static void req_lights(sim_t *s, sbuf *out)
{
	const lights_t *l = &s->lights;
	ok_begin(out);
	sb_printf(out, ",\"now_us\":%llu,\"dropped\":%llu,\"intervals\":[",
	          (unsigned long long)cycles_to_us_int(s, s->avr->cycle),
	          (unsigned long long)l->dropped);
	for (size_t i = 0; i < l->n; i++) {
		const light_interval *iv = &l->iv[i];
		sb_printf(out, "%s{\"src\":\"%s\",\"level\":%u,\"on_us\":%llu,\"off_us\":", i ? "," : "",
		          LIGHT_NAMES[iv->src], iv->level,
		          (unsigned long long)cycles_to_us_int(s, iv->on_cycle));
		if (iv->off_cycle == LIGHT_OPEN)
			sb_puts(out, "null}");
		else
			sb_printf(out, "%llu}", (unsigned long long)cycles_to_us_int(s, iv->off_cycle));
	}
	sb_puts(out, "]}");
}

static void req_distance(sim_t *s, const json_obj *req, sbuf *out)
{
	static const char *keys[2] = {"d1_um", "d2_um"};
	int any = 0;
	for (int i = 0; i < 2; i++) {
		const json_field *f = json_get(req, keys[i]);
		if (!f)
			continue;
		if (f->kind != JV_NUM) {
			char msg[64];
			snprintf(msg, sizeof(msg), "'%s' must be a number (um)", keys[i]);
			error_reply(out, msg);
			return;
		}
		any = 1;
	}
	if (!any) {
		error_reply(out, "give 'd1_um' and/or 'd2_um'");
		return;
	}
	for (int i = 0; i < 2; i++) {
		const json_field *f = json_get(req, keys[i]);
		if (f)
			rig_set_distance(&s->rig, i, f->num);
	}
	sb_puts(out, "{\"ok\":true}");
}

static void req_limit(sim_t *s, const json_obj *req, sbuf *out)
{
	const json_field *ax = json_get(req, "axis");
	const json_field *cl = json_get(req, "closed");
	int axis;
	if (!ax || ax->kind != JV_STR ||
	    (strcmp(ax->str, "X") && strcmp(ax->str, "Y") && strcmp(ax->str, "x") &&
	     strcmp(ax->str, "y"))) {
		error_reply(out, "'axis' must be \"X\" or \"Y\"");
		return;
	}
	axis = (ax->str[0] == 'X' || ax->str[0] == 'x') ? AXIS_X : AXIS_Y;
	if (!cl || (cl->kind != JV_BOOL && cl->kind != JV_NULL)) {
		error_reply(out, "'closed' must be true, false or null");
		return;
	}
	rig_force_limit(&s->rig, axis, cl->kind == JV_NULL ? -1 : cl->b);
	sb_puts(out, "{\"ok\":true}");
}

static const char *const AXIS_NAMES[AXIS_COUNT] = {"x", "y", "pol"};

static int parse_axis(const json_obj *req, sbuf *out)
{
	const json_field *ax = json_get(req, "axis");
	if (ax && ax->kind == JV_STR) {
		for (int a = 0; a < AXIS_COUNT; a++) {
			char up[8];
			size_t n = strlen(AXIS_NAMES[a]);
			for (size_t k = 0; k <= n; k++)
				up[k] = (char)(AXIS_NAMES[a][k] >= 'a' ? AXIS_NAMES[a][k] - 32 : AXIS_NAMES[a][k]);
			if (!strcmp(ax->str, AXIS_NAMES[a]) || !strcmp(ax->str, up))
				return a;
		}
	}
	error_reply(out, "'axis' must be \"X\", \"Y\" or \"POL\"");
	return -1;
}

static int want_clear(const json_obj *req, int dflt)
{
	const json_field *f = json_get(req, "clear");
	return f && f->kind == JV_BOOL ? f->b : dflt;
}

// Statistics of the logged rising edges of one axis since its last clear.
static void put_stats(sim_t *s, sbuf *out, const char *name, const steplog_t *a)
{
	uint64_t n = a->ring_head;
	uint64_t first = n > STEPLOG_RING ? n - STEPLOG_RING : 0;
	double sum = 0, sum2 = 0;
	uint64_t mn = UINT64_MAX, mx = 0, k = 0;
	for (uint64_t i = first + 1; i < n; i++) {
		uint64_t d = a->ring[i % STEPLOG_RING] - a->ring[(i - 1) % STEPLOG_RING];
		sum += (double)d;
		sum2 += (double)d * (double)d;
		if (d < mn)
			mn = d;
		if (d > mx)
			mx = d;
		k++;
	}
	sb_printf(out, ",\"%s\":{\"n\":%llu", name, (unsigned long long)a->n_edges);
	if (k) {
		double mean = sum / (double)k;
		double var = sum2 / (double)k - mean * mean;
		sb_printf(out, ",\"min_us\":%.4f,\"mean_us\":%.4f,\"max_us\":%.4f,\"jitter_us\":%.4f",
		          cycles_to_us(s, mn), mean * 1e6 / s->avr->frequency,
		          cycles_to_us(s, mx), sqrt(var > 0 ? var : 0) * 1e6 / s->avr->frequency);
	} else {
		sb_puts(out, ",\"min_us\":null,\"mean_us\":null,\"max_us\":null,\"jitter_us\":null");
	}
	const uint64_t *w[3] = {&a->min_high, &a->min_low, &a->min_setup};
	const char *wn[3] = {"min_high_us", "min_low_us", "min_setup_us"};
	for (int i = 0; i < 3; i++) {
		if (*w[i] == UINT64_MAX)
			sb_printf(out, ",\"%s\":null", wn[i]);
		else
			sb_printf(out, ",\"%s\":%.4f", wn[i], cycles_to_us(s, *w[i]));
	}
	sb_puts(out, "}");
}

static void req_step_stats(sim_t *s, const json_obj *req, sbuf *out)
{
	ok_begin(out);
	for (int a = 0; a < AXIS_COUNT; a++)
		put_stats(s, out, AXIS_NAMES[a], &s->rig.axis[a]);
	sb_puts(out, "}");
	if (want_clear(req, 0))
		for (int a = 0; a < AXIS_COUNT; a++)
			steplog_clear_stats(&s->rig.axis[a]);
}

// Rising-edge times of one axis not yet handed out, as cycle intervals.
static void req_step_log(sim_t *s, const json_obj *req, sbuf *out)
{
	int a = parse_axis(req, out);
	if (a < 0)
		return;
	steplog_t *l = &s->rig.axis[a];
	uint64_t n = l->ring_head;
	uint64_t first = l->ring_read;
	uint64_t lost = 0;
	if (n - first > STEPLOG_RING) {
		lost = n - first - STEPLOG_RING;
		first = n - STEPLOG_RING;
	}
	ok_begin(out);
	sb_printf(out, ",\"axis\":\"%s\",\"hz\":%u,\"lost\":%llu,\"first_cycle\":", AXIS_NAMES[a],
	          s->avr->frequency, (unsigned long long)lost);
	if (first < n)
		sb_printf(out, "%llu", (unsigned long long)l->ring[first % STEPLOG_RING]);
	else
		sb_puts(out, "null");
	sb_puts(out, ",\"intervals\":[");
	for (uint64_t i = first + 1; i < n; i++)
		sb_printf(out, "%s%llu", i == first + 1 ? "" : ",",
		          (unsigned long long)(l->ring[i % STEPLOG_RING] - l->ring[(i - 1) % STEPLOG_RING]));
	sb_puts(out, "]}");
	if (want_clear(req, 1))
		l->ring_read = n;
}

// State of the UART-pty bridge, for diagnosing a link that seems stuck.
static void req_uart(sim_t *s, sbuf *out)
{
	const pty_bridge *b = &s->pty;
	ok_begin(out);
	sb_printf(out,
	          ",\"connected\":%s,\"xon\":%s,\"to_avr\":%zu,\"from_avr\":%zu,\"dropped\":%llu}",
	          b->connected ? "true" : "false", b->xon ? "true" : "false", b->in_len - b->in_pos,
	          b->out_len,
	          (unsigned long long)b->out_dropped);
}

void sim_handle_request(void *ctx, const json_obj *req, sbuf *out)
{
	sim_t *s = ctx;
	const json_field *cmd = json_get(req, "cmd");
	if (!cmd || cmd->kind != JV_STR) {
		error_reply(out, "missing 'cmd'");
		return;
	}
	const char *c = cmd->str;
	if (!strcmp(c, "hello"))
		req_hello(s, out);
	else if (!strcmp(c, "time"))
		req_time(s, out);
	else if (!strcmp(c, "estop"))
		req_estop(s, req, out);
	else if (!strcmp(c, "reset")) {
		sim_reset(s);
		sb_puts(out, "{\"ok\":true}");
	} else if (!strcmp(c, "steps"))
		req_steps(s, out);
	else if (!strcmp(c, "carriage"))
		req_carriage(s, out);
	else if (!strcmp(c, "lights"))
		req_lights(s, out);
	else if (!strcmp(c, "distance"))
		req_distance(s, req, out);
	else if (!strcmp(c, "limit"))
		req_limit(s, req, out);
	else if (!strcmp(c, "fault"))
		error_reply(out, "unsupported: byte-level faults (simavr runs the real firmware on a clean "
		                 "UART; use the twin)");
	else if (!strcmp(c, "step_stats"))
		req_step_stats(s, req, out);
	else if (!strcmp(c, "step_log"))
		req_step_log(s, req, out);
	else if (!strcmp(c, "uart"))
		req_uart(s, out);
	else if (!strcmp(c, "quit")) {
		s->quit = 1;
		sb_puts(out, "{\"ok\":true}");
	} else {
		char msg[JSON_MAX_STR + 32];
		snprintf(msg, sizeof(msg), "unknown cmd '%s'", c);
		error_reply(out, msg);
	}
}
