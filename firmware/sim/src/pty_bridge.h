// pty_bridge.h: UART0 <-> pty, pumped from the simulation loop.
//
// Replaces uart_pty's connect step and its I/O thread: the thread polls the
// pty with a 500 us select timeout before it forwards the AVR's output, which
// adds up to half a millisecond to every reply (the serial round trip of a
// PING is about 1.1 ms on the wire). Here the simulation loop moves bytes
// both ways between its bursts, and the pty's master fd wakes it from its
// pacing sleep when the host writes. The pty is opened with openpty(), as
// uart_pty does; no fixed link in /tmp is made.
//
// While no program has the pty open (the master sees POLLHUP), the firmware's
// output is dropped, as a USB-serial chip drops what no host reads: a host
// that opens the port late does not get a stale, possibly cut, boot line.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "sim_avr.h"

enum { PTY_OUT_CAP = 1 << 16, PTY_IN_CAP = 4096 };

typedef struct {
	avr_t *avr;
	int master;
	char slavename[64];
	int connected;          // some program has the slave open
	struct avr_irq_t *uart_in;
	int xon;                // the UART's receive FIFO has room
	uint8_t out[PTY_OUT_CAP];
	size_t out_head, out_len;
	uint64_t out_dropped;   // AVR output lost because nobody had the pty open or read it
	uint8_t in[PTY_IN_CAP];
	size_t in_pos, in_len;
} pty_bridge;

// Opens the pty and connects UART `uart` ('0'..'3'). Returns 0 or -1 (errno).
int pty_bridge_open(pty_bridge *b, avr_t *avr, char uart);
// Moves pending bytes both ways without blocking.
void pty_bridge_pump(pty_bridge *b);
// poll() events the bridge waits for on b->master right now.
short pty_bridge_events(const pty_bridge *b);
void pty_bridge_close(pty_bridge *b);
