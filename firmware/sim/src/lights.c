// lights.c: records light on-intervals from pin edges and the OC4C PWM duty.
#include "lights.h"

#include <stdlib.h>
#include <string.h>

#include "avr_ioport.h"
#include "sim_io.h"
#include "sim_irq.h"

const char *const LIGHT_NAMES[LIGHT_COUNT] = {"LED",   "PROJ",  "SHUT0", "SHUT1",
                                              "SHUT2", "TRIG0", "TRIG1", "TRIG2"};

// ATmega2560 data-space addresses (datasheet, register summary).
enum {
	REG_PORTH = 0x102,
	REG_DDRH = 0x101,
	REG_TCCR4A = 0xA0,
	REG_TCCR4B = 0xA1,
	REG_ICR4L = 0xA6,
	REG_ICR4H = 0xA7,
	REG_OCR4AL = 0xA8,
	REG_OCR4AH = 0xA9,
	REG_OCR4CL = 0xAC,
	REG_OCR4CH = 0xAD,
	LED_BIT = 5, // PH5 = OC4C = Arduino 8
};

static const uint16_t HOOKED_REGS[] = {REG_TCCR4A, REG_TCCR4B, REG_ICR4L, REG_OCR4AL, REG_OCR4CL};
enum { N_HOOKED = sizeof(HOOKED_REGS) / sizeof(HOOKED_REGS[0]) };

typedef struct {
	char port;
	int bit;
} pin_ref;

// Digital light pins; LIGHT_LED is handled through the PWM logic.
static const pin_ref LIGHT_PIN[LIGHT_COUNT] = {
    {'H', 5}, {'B', 4}, {'H', 1}, {'A', 1}, {'A', 5}, {'H', 0}, {'A', 3}, {'A', 7},
};

typedef struct {
	lights_t *l;
	int src;
} light_hook;

static light_hook hooks[LIGHT_COUNT];

static void set_level(lights_t *l, int src, int level)
{
	if (level == l->level[src])
		return;
	uint64_t now = l->avr->cycle;
	if (l->open_idx[src] >= 0) {
		l->iv[l->open_idx[src]].off_cycle = now;
		l->open_idx[src] = -1;
	}
	l->level[src] = level;
	if (level <= 0)
		return;
	if (l->n == l->cap) {
		size_t cap = l->cap ? l->cap * 2 : 1024;
		light_interval *p = cap <= (1u << 22) ? realloc(l->iv, cap * sizeof(*p)) : NULL;
		if (!p) {
			l->dropped++;
			return;
		}
		l->iv = p;
		l->cap = cap;
	}
	l->iv[l->n] = (light_interval){.src = (uint8_t)src, .level = (uint8_t)level,
	                               .on_cycle = now, .off_cycle = LIGHT_OPEN};
	l->open_idx[src] = (int64_t)l->n;
	l->n++;
}

// The register value as it will be after the write in progress.
static unsigned reg(const lights_t *l, uint16_t addr, uint16_t waddr, uint8_t wv)
{
	return addr == waddr ? wv : l->avr->data[addr];
}

// LED level from timer 4's waveform mode and OC4C's compare output mode.
static int led_level(const lights_t *l, uint16_t waddr, uint8_t wv)
{
	unsigned tccra = reg(l, REG_TCCR4A, waddr, wv);
	unsigned tccrb = reg(l, REG_TCCR4B, waddr, wv);
	unsigned com = (tccra >> 2) & 3; // COM4C1:0
	unsigned wgm = (tccra & 3) | ((tccrb >> 1) & 0x0c);
	unsigned cs = tccrb & 7;
	int pin = (l->avr->data[REG_DDRH] >> LED_BIT) & (l->avr->data[REG_PORTH] >> LED_BIT) & 1;
	if (waddr == REG_PORTH)
		pin = (l->avr->data[REG_DDRH] >> LED_BIT) & (wv >> LED_BIT) & 1;
	unsigned top;
	switch (wgm) {
	case 1: case 5: top = 0xff; break;
	case 2: case 6: top = 0x1ff; break;
	case 3: case 7: top = 0x3ff; break;
	case 8: case 10: case 14:
		top = reg(l, REG_ICR4L, waddr, wv) | (l->avr->data[REG_ICR4H] << 8);
		break;
	case 9: case 11: case 15:
		top = reg(l, REG_OCR4AL, waddr, wv) | (l->avr->data[REG_OCR4AH] << 8);
		break;
	default: top = 0; break; // not a PWM mode
	}
	int ddr = (l->avr->data[REG_DDRH] >> LED_BIT) & 1;
	if (!(com & 2) || top == 0 || !ddr)
		return pin ? 255 : 0; // OC4C disconnected: the port bit drives the pin
	if (cs == 0)
		return 0; // timer stopped: OC4C holds its last state, taken as off
	unsigned ocr = reg(l, REG_OCR4CL, waddr, wv) | (l->avr->data[REG_OCR4CH] << 8);
	if (ocr > top)
		ocr = top;
	double duty = (double)ocr / (double)top;
	if (com == 3)
		duty = 1.0 - duty; // inverting mode
	int level = (int)(duty * 255.0 + 0.5);
	return level;
}

static void on_reg_write(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
	lights_t *l = param;
	for (int i = 0; i < N_HOOKED; i++)
		if (HOOKED_REGS[i] == addr && l->own_write[i])
			avr->data[addr] = v; // no simavr module stores this register
	set_level(l, LIGHT_LED, led_level(l, addr, v));
}

static void on_pin(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	light_hook *h = param;
	if (h->src == LIGHT_LED)
		set_level(h->l, LIGHT_LED, led_level(h->l, 0, 0));
	else
		set_level(h->l, h->src, value ? 1 : 0);
}

void lights_init(lights_t *l, avr_t *avr)
{
	memset(l, 0, sizeof(*l));
	l->avr = avr;
	for (int i = 0; i < LIGHT_COUNT; i++) {
		l->open_idx[i] = -1;
		hooks[i] = (light_hook){.l = l, .src = i};
		avr_irq_t *irq =
		    avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(LIGHT_PIN[i].port), LIGHT_PIN[i].bit);
		avr_irq_register_notify(irq, on_pin, &hooks[i]);
	}
	for (int i = 0; i < N_HOOKED; i++) {
		avr_io_addr_t a = AVR_DATA_TO_IO(HOOKED_REGS[i]);
		l->own_write[i] = avr->io[a].w.c == NULL;
		avr_register_io_write(avr, HOOKED_REGS[i], on_reg_write, l);
	}
}

void lights_free(lights_t *l)
{
	free(l->iv);
	l->iv = NULL;
	l->n = l->cap = 0;
}

void lights_after_reset(lights_t *l)
{
	// Reset releases every pin; the MOSFETs and optocouplers switch off.
	for (int i = 0; i < LIGHT_COUNT; i++) {
		avr_irq_t *irq = avr_io_getirq(l->avr, AVR_IOCTL_IOPORT_GETIRQ(LIGHT_PIN[i].port),
		                               LIGHT_PIN[i].bit);
		if (irq)
			irq->value = 0;
		set_level(l, i, 0);
	}
}
