// rig.c: step counting, carriage model, limit/index/e-stop inputs, distance ADC.
#include "rig.h"

#include <math.h>
#include <string.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "sim_irq.h"

// Pin map: firmware/src/board_pins.h (AVR port letter, bit).
typedef struct {
	char port;
	int bit;
} pin_ref;

static const pin_ref STEP_PIN[AXIS_COUNT] = {{'F', 0}, {'F', 6}, {'A', 4}};
static const pin_ref DIR_PIN[AXIS_COUNT] = {{'F', 1}, {'F', 7}, {'A', 6}};
static const pin_ref EN_PIN[AXIS_COUNT] = {{'D', 7}, {'F', 2}, {'A', 2}};

enum { IN_XMIN = 0, IN_YMIN, IN_INDEX, IN_ESTOP };
static const pin_ref INPUT_PIN[4] = {{'E', 5}, {'J', 1}, {'E', 4}, {'D', 2}};
static const int DIST_ADC[2] = {ADC_IRQ_ADC3, ADC_IRQ_ADC4};

// One hook parameter per watched pin.
typedef struct {
	rig_t *rig;
	int axis;
	int kind; // 0 step, 1 dir, 2 enable
} pin_hook;

static pin_hook hooks[AXIS_COUNT * 3];

static void update_inputs(rig_t *r);

static void drive_pin(rig_t *r, int which, int level)
{
	if (r->in_level[which] == level)
		return;
	r->in_level[which] = level;
	const pin_ref *p = &INPUT_PIN[which];
	int pi = p->port - 'A';
	uint8_t m = (uint8_t)(1u << p->bit);
	r->ext_mask[pi] |= m;
	if (level)
		r->ext_value[pi] |= m;
	else
		r->ext_value[pi] &= (uint8_t)~m;
	avr_ioport_external_t ext = {.name = (unsigned)p->port, .mask = r->ext_mask[pi],
	                             .value = r->ext_value[pi]};
	avr_ioctl(r->avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(p->port), &ext);
	avr_irq_t *irq = avr_io_getirq(r->avr, AVR_IOCTL_IOPORT_GETIRQ(p->port), p->bit);
	if (irq)
		avr_raise_irq(irq, (uint32_t)level);
}

static void on_pin(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	pin_hook *h = param;
	rig_t *r = h->rig;
	steplog_t *s = &r->axis[h->axis];
	uint64_t now = r->avr->cycle;
	int level = value ? 1 : 0;
	if (h->kind == 1) {
		steplog_dir_pin(s, level, now);
		return;
	}
	if (h->kind == 2) {
		s->en_level = level;
		return;
	}
	int d = steplog_step_pin(s, level, now);
	if (!d)
		return;
	// A disabled driver (EN high) does not move the motor; the pulse still counts.
	if (s->en_level)
		return;
	if (h->axis == AXIS_POL) {
		r->pol_steps += d;
		if (r->pol_steps >= RIG_POL_STEPS_PER_REV)
			r->pol_steps -= RIG_POL_STEPS_PER_REV;
		if (r->pol_steps < 0)
			r->pol_steps += RIG_POL_STEPS_PER_REV;
	} else {
		int a = h->axis;
		double travel = a == AXIS_X ? r->cfg.travel_x_um : r->cfg.travel_y_um;
		int64_t next = r->pos_steps[a] + d;
		double um = (double)next * RIG_UM_PER_STEP;
		if (um < -r->cfg.overtravel_um || um > travel)
			r->stalled[a]++; // against the hard stop: the motor skips
		else
			r->pos_steps[a] = next;
	}
	update_inputs(r);
}

double rig_x_um(const rig_t *r) { return (double)r->pos_steps[AXIS_X] * RIG_UM_PER_STEP; }
double rig_y_um(const rig_t *r) { return (double)r->pos_steps[AXIS_Y] * RIG_UM_PER_STEP; }

double rig_pol_deg(const rig_t *r)
{
	return r->pol_steps * (360.0 / RIG_POL_STEPS_PER_REV);
}

int rig_limit_closed(const rig_t *r, int axis)
{
	if (r->limit_force[axis] >= 0)
		return r->limit_force[axis];
	return r->pos_steps[axis] <= 0;
}

int rig_index_active(const rig_t *r)
{
	double a = rig_pol_deg(r);
	double off = a > 180.0 ? 360.0 - a : a;
	return off <= RIG_INDEX_HALF_WIDTH_DEG;
}

// Active levels from board_pins.h: switches and index LOW when active,
// e-stop HIGH when pressed.
static void update_inputs(rig_t *r)
{
	drive_pin(r, IN_XMIN, rig_limit_closed(r, AXIS_X) ? 0 : 1);
	drive_pin(r, IN_YMIN, rig_limit_closed(r, AXIS_Y) ? 0 : 1);
	drive_pin(r, IN_INDEX, rig_index_active(r) ? 0 : 1);
	drive_pin(r, IN_ESTOP, r->estop_pressed ? 1 : 0);
}

static void drive_adc(rig_t *r, int which)
{
	double f = (r->dist_um[which] - RIG_DIST_MIN_UM) / (RIG_DIST_MAX_UM - RIG_DIST_MIN_UM);
	if (f < 0)
		f = 0; // the sensor's output saturates outside its range
	if (f > 1)
		f = 1;
	avr_irq_t *irq = avr_io_getirq(r->avr, AVR_IOCTL_ADC_GETIRQ, DIST_ADC[which]);
	if (irq)
		avr_raise_irq(irq, (uint32_t)lround(f * 5000.0)); // millivolts
}

void rig_init(rig_t *r, avr_t *avr, const rig_config *cfg)
{
	memset(r, 0, sizeof(*r));
	r->avr = avr;
	r->cfg = *cfg;
	r->pos_steps[AXIS_X] = llround(cfg->start_x_um / RIG_UM_PER_STEP);
	r->pos_steps[AXIS_Y] = llround(cfg->start_y_um / RIG_UM_PER_STEP);
	double p = fmod(cfg->start_pol_deg, 360.0);
	if (p < 0)
		p += 360.0;
	r->pol_steps = p * RIG_POL_STEPS_PER_REV / 360.0;
	r->limit_force[0] = r->limit_force[1] = -1;
	r->dist_um[0] = r->dist_um[1] = 400000.0;
	for (int i = 0; i < 4; i++)
		r->in_level[i] = -1;
	for (int a = 0; a < AXIS_COUNT; a++) {
		steplog_init(&r->axis[a]);
		const pin_ref *pins[3] = {&STEP_PIN[a], &DIR_PIN[a], &EN_PIN[a]};
		for (int k = 0; k < 3; k++) {
			pin_hook *h = &hooks[a * 3 + k];
			h->rig = r;
			h->axis = a;
			h->kind = k;
			avr_irq_t *irq =
			    avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(pins[k]->port), pins[k]->bit);
			avr_irq_register_notify(irq, on_pin, h);
		}
	}
	update_inputs(r);
	drive_adc(r, 0);
	drive_adc(r, 1);
}

void rig_after_reset(rig_t *r)
{
	// The reset zeroed every I/O register, PINx included, but the pin IRQs
	// keep their old values and would filter out a re-raise of the same
	// level. Invert each input IRQ's remembered value so that re-driving it
	// notifies the port and sets PINx again.
	for (int i = 0; i < 4; i++) {
		const pin_ref *p = &INPUT_PIN[i];
		avr_irq_t *irq = avr_io_getirq(r->avr, AVR_IOCTL_IOPORT_GETIRQ(p->port), p->bit);
		if (irq)
			irq->value = r->in_level[i] ? 0 : 1;
		r->in_level[i] = -1;
	}
	update_inputs(r);
	// The released outputs are high-impedance; the drivers' inputs read low.
	for (int a = 0; a < AXIS_COUNT; a++) {
		const pin_ref *pins[3] = {&STEP_PIN[a], &DIR_PIN[a], &EN_PIN[a]};
		for (int k = 0; k < 3; k++) {
			avr_irq_t *irq =
			    avr_io_getirq(r->avr, AVR_IOCTL_IOPORT_GETIRQ(pins[k]->port), pins[k]->bit);
			if (irq)
				irq->value = 0;
		}
		steplog_t *s = &r->axis[a];
		steplog_step_pin(s, 0, r->avr->cycle);
		steplog_dir_pin(s, 0, r->avr->cycle);
		s->en_level = 0;
	}
}

void rig_set_estop(rig_t *r, int pressed)
{
	r->estop_pressed = pressed ? 1 : 0;
	update_inputs(r);
}

void rig_force_limit(rig_t *r, int axis, int mode)
{
	r->limit_force[axis] = mode;
	update_inputs(r);
}

void rig_set_distance(rig_t *r, int which, double um)
{
	r->dist_um[which] = um;
	drive_adc(r, which);
}
