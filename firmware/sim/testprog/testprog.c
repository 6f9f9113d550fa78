// testprog.c: a tiny ATmega2560 program for testing the simavr harness
// without the real firmware. It drives the pins of firmware/src/board_pins.h
// on command and echoes every line it receives. UART0 at 250000 baud.
//
// Commands (one per line, reply "ok ..." or "err ..."):
//   S <x|y|p> <steps, signed> <period_us>  step pulses, 4 us high
//   L <0-255>                              LED panel PWM level (OC4C, like analogWrite)
//   O <P|S0|S1|S2|T0|T1|T2> <ms>            switch a light on for ms, then off
//   I                                      report the inputs and the ADC
//   W                                      reset through the watchdog
// At boot it increments a boot counter in EEPROM and prints "boot n=<n> mcusr=<hex>".
#include <avr/eeprom.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static uint8_t mcusr_at_boot __attribute__((section(".noinit")));

// Read MCUSR before anything clears it, and stop a watchdog left running.
void early(void) __attribute__((naked, used, section(".init3")));
void early(void)
{
	mcusr_at_boot = MCUSR;
	MCUSR = 0;
	wdt_disable();
}

static int uart_putc(char c, FILE *f)
{
	(void)f;
	while (!(UCSR0A & _BV(UDRE0)))
		;
	UDR0 = (uint8_t)c;
	return 0;
}

static FILE uart_out = FDEV_SETUP_STREAM(uart_putc, NULL, _FDEV_SETUP_WRITE);

// Timer 1 free-running at 2 MHz (prescaler 8) is the time base.
static void wait_us(uint16_t us)
{
	uint16_t start = TCNT1;
	uint16_t ticks = (uint16_t)(us * 2u);
	while ((uint16_t)(TCNT1 - start) < ticks)
		;
}

static void wait_ms(uint16_t ms)
{
	while (ms--)
		wait_us(1000);
}

static void led_level(uint8_t level)
{
	if (level == 0 || level == 255) {
		TCCR4A &= (uint8_t)~_BV(COM4C1);
		if (level)
			PORTH |= _BV(PH5);
		else
			PORTH &= (uint8_t)~_BV(PH5);
		return;
	}
	TCCR4A |= _BV(COM4C1);
	OCR4C = level;
}

static volatile uint8_t *light_port(const char *name, uint8_t *mask)
{
	if (!strcmp(name, "P")) { *mask = _BV(PB4); return &PORTB; }
	if (!strcmp(name, "S0")) { *mask = _BV(PH1); return &PORTH; }
	if (!strcmp(name, "T0")) { *mask = _BV(PH0); return &PORTH; }
	if (!strcmp(name, "S1")) { *mask = _BV(PA1); return &PORTA; }
	if (!strcmp(name, "T1")) { *mask = _BV(PA3); return &PORTA; }
	if (!strcmp(name, "S2")) { *mask = _BV(PA5); return &PORTA; }
	if (!strcmp(name, "T2")) { *mask = _BV(PA7); return &PORTA; }
	return NULL;
}

static uint16_t adc_read(uint8_t ch)
{
	ADMUX = _BV(REFS0) | (ch & 7); // AVCC reference
	ADCSRB = 0;
	ADCSRA |= _BV(ADSC);
	while (ADCSRA & _BV(ADSC))
		;
	return ADC;
}

static void do_steps(char axis, long n, uint16_t period)
{
	volatile uint8_t *port;
	uint8_t step, dir;
	switch (axis) {
	case 'x': port = &PORTF; step = _BV(PF0); dir = _BV(PF1); break;
	case 'y': port = &PORTF; step = _BV(PF6); dir = _BV(PF7); break;
	default: port = &PORTA; step = _BV(PA4); dir = _BV(PA6); break;
	}
	if (n < 0) {
		*port &= (uint8_t)~dir;
		n = -n;
	} else {
		*port |= dir;
	}
	wait_us(2); // direction setup time
	for (long i = 0; i < n; i++) {
		*port |= step;
		wait_us(4);
		*port &= (uint8_t)~step;
		wait_us(period > 4 ? (uint16_t)(period - 4) : 1);
	}
}

static void run(char *line)
{
	char *tok = strtok(line, " ");
	if (!tok)
		return;
	if (!strcmp(tok, "S")) {
		char *a = strtok(NULL, " "), *n = strtok(NULL, " "), *p = strtok(NULL, " ");
		if (!a || !n || !p) { printf("err args\n"); return; }
		do_steps(a[0], atol(n), (uint16_t)atol(p));
		printf("ok steps\n");
	} else if (!strcmp(tok, "L")) {
		char *l = strtok(NULL, " ");
		if (!l) { printf("err args\n"); return; }
		led_level((uint8_t)atoi(l));
		printf("ok led\n");
	} else if (!strcmp(tok, "O")) {
		char *s = strtok(NULL, " "), *ms = strtok(NULL, " ");
		uint8_t mask;
		volatile uint8_t *port = s ? light_port(s, &mask) : NULL;
		if (!port || !ms) { printf("err args\n"); return; }
		*port |= mask;
		wait_ms((uint16_t)atol(ms));
		*port &= (uint8_t)~mask;
		printf("ok light\n");
	} else if (!strcmp(tok, "I")) {
		printf("ok in xmin=%d ymin=%d index=%d estop=%d a3=%u a4=%u\n", (PINE >> PE5) & 1,
		       (PINJ >> PJ1) & 1, (PINE >> PE4) & 1, (PIND >> PD2) & 1, adc_read(3), adc_read(4));
	} else if (!strcmp(tok, "W")) {
		printf("ok reset\n");
		while (!(UCSR0A & _BV(TXC0)))
			;
		wdt_enable(WDTO_15MS);
		for (;;)
			;
	} else {
		printf("err unknown\n");
	}
}

int main(void)
{
	// 250000 baud: U2X, UBRR = 16e6 / (8 * 250000) - 1 = 7; the datasheet's
	// exact entry for 16 MHz.
	UCSR0A = _BV(U2X0);
	UBRR0 = 7;
	UCSR0B = _BV(RXEN0) | _BV(TXEN0);
	UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
	stdout = &uart_out;

	TCCR1A = 0;
	TCCR1B = _BV(CS11); // 2 MHz
	// Timer 4: 8-bit phase-correct PWM at 490 Hz, as the Arduino core sets it.
	TCCR4A = _BV(WGM40);
	TCCR4B = _BV(CS41) | _BV(CS40);
	ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);

	DDRF |= _BV(PF0) | _BV(PF1) | _BV(PF6) | _BV(PF7) | _BV(PF2);
	DDRD |= _BV(PD7);
	DDRA |= _BV(PA4) | _BV(PA6) | _BV(PA2) | _BV(PA1) | _BV(PA3) | _BV(PA5) | _BV(PA7);
	DDRH |= _BV(PH5) | _BV(PH1) | _BV(PH0);
	DDRB |= _BV(PB4);
	PORTE |= _BV(PE5) | _BV(PE4); // pull-ups on the switches and the index
	PORTJ |= _BV(PJ1);

	uint16_t boots = eeprom_read_word((uint16_t *)0);
	boots = boots == 0xffff ? 1 : (uint16_t)(boots + 1);
	eeprom_write_word((uint16_t *)0, boots);
	printf("boot n=%u mcusr=%02x\n", boots, mcusr_at_boot);

	char line[64];
	uint8_t len = 0;
	for (;;) {
		while (!(UCSR0A & _BV(RXC0)))
			;
		char c = (char)UDR0;
		if (c == '\r')
			continue;
		if (c == '\n') {
			line[len] = 0;
			printf("> %s\n", line);
			run(line);
			len = 0;
			continue;
		}
		if (len < sizeof(line) - 1)
			line[len++] = c;
	}
}
