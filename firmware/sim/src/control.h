// control.h: UNIX-socket server of the JSON-lines control channel.
//
// Non-blocking; served from the simulation loop between bursts of AVR
// cycles, so request handlers see the simulation stopped at a cycle boundary
// and need no locking. Protocol: docs/emulator-control.md.
#pragma once

#include <stddef.h>
#include <time.h>

#include "json.h"

enum { CONTROL_MAX_CLIENTS = 8, CONTROL_MAX_LINE = 4096 };

// Handles one parsed request and appends the reply object (no newline) to out.
typedef void (*control_handler)(void *ctx, const json_obj *req, sbuf *out);

typedef struct {
	int fd;
	char in[CONTROL_MAX_LINE];
	size_t in_len;
	int discarding; // an over-long line is being skipped up to its LF
	sbuf out;
	size_t out_sent;
} control_client;

typedef struct {
	int listen_fd;
	char path[256];
	control_client clients[CONTROL_MAX_CLIENTS];
	control_handler handler;
	void *ctx;
	// One more fd to wake up for (the pty), or -1; its events are not consumed here.
	int extra_fd;
	short extra_events;
} control_server;

// Creates the socket at path (replacing a stale one). Returns 0 or -1 (errno).
int control_open(control_server *s, const char *path, control_handler h, void *ctx);
// Accepts, reads and answers whatever is pending; waits at most timeout
// (NULL = do not wait) for activity first.
void control_poll(control_server *s, const struct timespec *timeout);
void control_close(control_server *s);
