// control.c: non-blocking JSON-lines server on a UNIX stream socket.
#define _GNU_SOURCE
#include "control.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

enum { MAX_PENDING_OUT = 64 << 20 }; // drop a client that stops reading

static void client_drop(control_client *c)
{
	if (c->fd >= 0)
		close(c->fd);
	c->fd = -1;
	c->in_len = 0;
	c->discarding = 0;
	sb_free(&c->out);
	c->out_sent = 0;
}

int control_open(control_server *s, const char *path, control_handler h, void *ctx)
{
	memset(s, 0, sizeof(*s));
	s->listen_fd = -1;
	for (int i = 0; i < CONTROL_MAX_CLIENTS; i++) {
		s->clients[i].fd = -1;
		sb_init(&s->clients[i].out);
	}
	s->handler = h;
	s->ctx = ctx;
	s->extra_fd = -1;
	struct sockaddr_un addr = {.sun_family = AF_UNIX};
	if (strlen(path) >= sizeof(addr.sun_path) || strlen(path) >= sizeof(s->path)) {
		errno = ENAMETOOLONG;
		return -1;
	}
	strcpy(addr.sun_path, path);
	strcpy(s->path, path);
	int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
	if (fd < 0)
		return -1;
	unlink(path);
	if (bind(fd, (struct sockaddr *)&addr, sizeof(addr)) < 0 || listen(fd, 8) < 0) {
		int e = errno;
		close(fd);
		errno = e;
		return -1;
	}
	s->listen_fd = fd;
	signal(SIGPIPE, SIG_IGN); // a client that went away must not kill the harness
	return 0;
}

static void handle_line(control_server *s, control_client *c, const char *line, size_t len)
{
	json_obj req;
	char err[160];
	if (len == 0)
		return; // blank lines are ignored
	if (json_parse_flat(line, len, &req, err, sizeof(err)) != 0) {
		sb_puts(&c->out, "{\"ok\":false,\"error\":");
		sb_json_str(&c->out, err);
		sb_puts(&c->out, "}\n");
		return;
	}
	size_t mark = c->out.len;
	s->handler(s->ctx, &req, &c->out);
	if (c->out.oom) {
		c->out.len = mark;
		c->out.oom = 0;
		sb_puts(&c->out, "{\"ok\":false,\"error\":\"reply too large\"}");
	}
	sb_puts(&c->out, "\n");
}

static void client_flush(control_client *c);

static void client_read(control_server *s, control_client *c)
{
	char buf[4096];
	for (;;) {
		ssize_t r = read(c->fd, buf, sizeof(buf));
		if (r == 0) {
			client_flush(c); // answer what a half-closed client already sent
			client_drop(c);
			return;
		}
		if (r < 0) {
			if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)
				client_drop(c);
			return;
		}
		for (ssize_t i = 0; i < r; i++) {
			char ch = buf[i];
			if (ch == '\n') {
				if (c->discarding) {
					sb_puts(&c->out, "{\"ok\":false,\"error\":\"request line too long\"}\n");
					c->discarding = 0;
				} else {
					handle_line(s, c, c->in, c->in_len);
				}
				c->in_len = 0;
				continue;
			}
			if (c->discarding)
				continue;
			if (c->in_len + 1 >= sizeof(c->in)) {
				c->discarding = 1;
				c->in_len = 0;
				continue;
			}
			c->in[c->in_len++] = ch;
		}
		if (c->out.len - c->out_sent > MAX_PENDING_OUT) {
			client_drop(c);
			return;
		}
	}
}

static void client_flush(control_client *c)
{
	while (c->fd >= 0 && c->out_sent < c->out.len) {
		ssize_t w = send(c->fd, c->out.buf + c->out_sent, c->out.len - c->out_sent,
		                 MSG_NOSIGNAL | MSG_DONTWAIT);
		if (w < 0) {
			if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)
				client_drop(c);
			return;
		}
		c->out_sent += (size_t)w;
	}
	if (c->fd >= 0 && c->out_sent == c->out.len) {
		sb_clear(&c->out);
		c->out_sent = 0;
	}
}

void control_poll(control_server *s, const struct timespec *timeout)
{
	struct pollfd pfd[CONTROL_MAX_CLIENTS + 2];
	int idx[CONTROL_MAX_CLIENTS + 2];
	int n = 0;
	if (s->listen_fd < 0)
		return;
	pfd[n] = (struct pollfd){.fd = s->listen_fd, .events = POLLIN};
	idx[n++] = -1;
	if (s->extra_fd >= 0 && s->extra_events) {
		pfd[n] = (struct pollfd){.fd = s->extra_fd, .events = s->extra_events};
		idx[n++] = -2;
	}
	for (int i = 0; i < CONTROL_MAX_CLIENTS; i++) {
		control_client *c = &s->clients[i];
		if (c->fd < 0)
			continue;
		short ev = POLLIN;
		if (c->out_sent < c->out.len)
			ev |= POLLOUT;
		pfd[n] = (struct pollfd){.fd = c->fd, .events = ev};
		idx[n++] = i;
	}
	struct timespec zero = {0, 0};
	int r = ppoll(pfd, (nfds_t)n, timeout ? timeout : &zero, NULL);
	if (r <= 0)
		return;
	for (int k = 0; k < n; k++) {
		if (!pfd[k].revents || idx[k] == -2)
			continue;
		if (idx[k] < 0) {
			int fd = accept4(s->listen_fd, NULL, NULL, SOCK_NONBLOCK | SOCK_CLOEXEC);
			if (fd < 0)
				continue;
			int slot = -1;
			for (int i = 0; i < CONTROL_MAX_CLIENTS; i++)
				if (s->clients[i].fd < 0) {
					slot = i;
					break;
				}
			if (slot < 0) {
				static const char busy[] = "{\"ok\":false,\"error\":\"too many control clients\"}\n";
				ssize_t ignored = send(fd, busy, sizeof(busy) - 1, MSG_NOSIGNAL | MSG_DONTWAIT);
				(void)ignored;
				close(fd);
				continue;
			}
			s->clients[slot].fd = fd;
			continue;
		}
		control_client *c = &s->clients[idx[k]];
		if (pfd[k].revents & (POLLIN | POLLHUP | POLLERR))
			client_read(s, c);
		if (c->fd >= 0)
			client_flush(c);
	}
}

void control_close(control_server *s)
{
	for (int i = 0; i < CONTROL_MAX_CLIENTS; i++) {
		client_flush(&s->clients[i]);
		client_drop(&s->clients[i]);
	}
	if (s->listen_fd >= 0) {
		close(s->listen_fd);
		unlink(s->path);
	}
	s->listen_fd = -1;
}
