// pty_bridge.c: non-blocking UART <-> pty bridge (see pty_bridge.h).
#define _GNU_SOURCE
#include "pty_bridge.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <string.h>
#include <termios.h>
#include <unistd.h>

#include "avr_uart.h"
#include "sim_io.h"
#include "sim_irq.h"

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	pty_bridge *b = param;
	if (b->out_len == PTY_OUT_CAP) {
		b->out_dropped++; // like a USB-serial chip whose host stopped reading
		return;
	}
	b->out[(b->out_head + b->out_len) % PTY_OUT_CAP] = (uint8_t)value;
	b->out_len++;
}

static void push_input(pty_bridge *b)
{
	// The UART raises XOFF (clearing xon) when its receive FIFO is full.
	while (b->xon && b->in_pos < b->in_len)
		avr_raise_irq(b->uart_in, b->in[b->in_pos++]);
}

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	(void)value;
	pty_bridge *b = param;
	b->xon = 1;
	push_input(b);
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	(void)value;
	((pty_bridge *)param)->xon = 0;
}

int pty_bridge_open(pty_bridge *b, avr_t *avr, char uart)
{
	memset(b, 0, sizeof(*b));
	b->avr = avr;
	b->master = -1;
	int slave = -1;
	if (openpty(&b->master, &slave, b->slavename, NULL, NULL) < 0)
		return -1;
	struct termios tio;
	tcgetattr(slave, &tio);
	cfmakeraw(&tio);
	tcsetattr(slave, TCSANOW, &tio);
	close(slave); // from now on POLLHUP on the master means nobody has the port open
	fcntl(b->master, F_SETFL, fcntl(b->master, F_GETFL) | O_NONBLOCK);
	fcntl(b->master, F_SETFD, FD_CLOEXEC);

	// No console echo of the UART (simavr's STDIO flag), and no usleep()
	// while the firmware polls the UART status: the main loop paces.
	uint32_t f = 0;
	avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS(uart), &f);
	f &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
	avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS(uart), &f);

	avr_irq_t *out = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_OUTPUT);
	b->uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_INPUT);
	avr_irq_t *xon = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_OUT_XON);
	avr_irq_t *xoff = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_OUT_XOFF);
	if (!out || !b->uart_in || !xon || !xoff) {
		errno = ENODEV;
		return -1;
	}
	avr_irq_register_notify(out, on_uart_out, b);
	avr_irq_register_notify(xon, on_xon, b);
	avr_irq_register_notify(xoff, on_xoff, b);
	b->xon = 1;
	return 0;
}

void pty_bridge_pump(pty_bridge *b)
{
	struct pollfd p = {.fd = b->master, .events = POLLIN};
	b->connected = poll(&p, 1, 0) >= 0 && !(p.revents & POLLHUP);
	if (!b->connected) {
		b->out_dropped += b->out_len;
		b->out_len = 0;
		push_input(b); // what a client wrote before it closed still arrives
		return;
	}
	while (b->out_len) {
		size_t run = PTY_OUT_CAP - b->out_head;
		if (run > b->out_len)
			run = b->out_len;
		ssize_t w = write(b->master, b->out + b->out_head, run);
		if (w <= 0) {
			if (w < 0 && errno == EINTR)
				continue;
			break; // EAGAIN: the pty is full until someone reads
		}
		b->out_head = (b->out_head + (size_t)w) % PTY_OUT_CAP;
		b->out_len -= (size_t)w;
	}
	push_input(b);
	// Read more only when the UART can take it, so that a host writing too
	// fast is held back in the pty rather than dropped here.
	if (b->xon && b->in_pos == b->in_len) {
		ssize_t r = read(b->master, b->in, sizeof(b->in));
		if (r > 0) {
			b->in_pos = 0;
			b->in_len = (size_t)r;
			push_input(b);
		}
	}
}

short pty_bridge_events(const pty_bridge *b)
{
	short ev = 0;
	if (!b->connected)
		return 0; // POLLHUP would wake every poll; pump() checks each burst
	if (b->xon && b->in_pos == b->in_len)
		ev |= POLLIN;
	if (b->out_len)
		ev |= POLLOUT;
	return ev;
}

void pty_bridge_close(pty_bridge *b)
{
	if (b->master >= 0)
		close(b->master);
	b->master = -1;
}
