// json.c: flat-object JSON parser and output buffer for the control channel.
#include "json.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
	const char *s;
	size_t len, i;
	char *err;
	size_t errlen;
} cursor;

static int fail(cursor *c, const char *what)
{
	snprintf(c->err, c->errlen, "malformed JSON at byte %zu: %s", c->i, what);
	return -1;
}

static void skip_ws(cursor *c)
{
	while (c->i < c->len &&
	       (c->s[c->i] == ' ' || c->s[c->i] == '\t' || c->s[c->i] == '\r' || c->s[c->i] == '\n'))
		c->i++;
}

static int hexval(char ch)
{
	if (ch >= '0' && ch <= '9')
		return ch - '0';
	if (ch >= 'a' && ch <= 'f')
		return ch - 'a' + 10;
	if (ch >= 'A' && ch <= 'F')
		return ch - 'A' + 10;
	return -1;
}

// Parses a string at the cursor into out (NUL-terminated, at most cap-1 bytes).
// \u escapes outside ASCII become '?': nothing here needs more.
static int parse_string(cursor *c, char *out, size_t cap)
{
	size_t n = 0;
	if (c->i >= c->len || c->s[c->i] != '"')
		return fail(c, "expected a string");
	c->i++;
	while (c->i < c->len) {
		char ch = c->s[c->i++];
		if (ch == '"') {
			out[n] = 0;
			return 0;
		}
		if ((unsigned char)ch < 0x20)
			return fail(c, "control character in string");
		if (ch == '\\') {
			if (c->i >= c->len)
				return fail(c, "unterminated escape");
			char e = c->s[c->i++];
			switch (e) {
			case '"': ch = '"'; break;
			case '\\': ch = '\\'; break;
			case '/': ch = '/'; break;
			case 'b': ch = '\b'; break;
			case 'f': ch = '\f'; break;
			case 'n': ch = '\n'; break;
			case 'r': ch = '\r'; break;
			case 't': ch = '\t'; break;
			case 'u': {
				if (c->i + 4 > c->len)
					return fail(c, "short \\u escape");
				int v = 0;
				for (int k = 0; k < 4; k++) {
					int h = hexval(c->s[c->i + (size_t)k]);
					if (h < 0)
						return fail(c, "bad \\u escape");
					v = v * 16 + h;
				}
				c->i += 4;
				ch = (v > 0 && v < 0x80) ? (char)v : '?';
			} break;
			default:
				return fail(c, "bad escape");
			}
		}
		if (n + 1 >= cap)
			return fail(c, "string too long");
		out[n++] = ch;
	}
	return fail(c, "unterminated string");
}

static int parse_number(cursor *c, double *out)
{
	size_t start = c->i;
	if (c->i < c->len && c->s[c->i] == '-')
		c->i++;
	size_t digits = 0;
	while (c->i < c->len && c->s[c->i] >= '0' && c->s[c->i] <= '9') {
		c->i++;
		digits++;
	}
	if (!digits)
		return fail(c, "bad number");
	if (c->i < c->len && c->s[c->i] == '.') {
		c->i++;
		digits = 0;
		while (c->i < c->len && c->s[c->i] >= '0' && c->s[c->i] <= '9') {
			c->i++;
			digits++;
		}
		if (!digits)
			return fail(c, "bad fraction");
	}
	if (c->i < c->len && (c->s[c->i] == 'e' || c->s[c->i] == 'E')) {
		c->i++;
		if (c->i < c->len && (c->s[c->i] == '+' || c->s[c->i] == '-'))
			c->i++;
		digits = 0;
		while (c->i < c->len && c->s[c->i] >= '0' && c->s[c->i] <= '9') {
			c->i++;
			digits++;
		}
		if (!digits)
			return fail(c, "bad exponent");
	}
	char tmp[64];
	size_t n = c->i - start;
	if (n >= sizeof(tmp))
		return fail(c, "number too long");
	memcpy(tmp, c->s + start, n);
	tmp[n] = 0;
	*out = strtod(tmp, NULL);
	if (!isfinite(*out))
		return fail(c, "number out of range");
	return 0;
}

static int match_word(cursor *c, const char *w)
{
	size_t n = strlen(w);
	if (c->i + n <= c->len && memcmp(c->s + c->i, w, n) == 0) {
		c->i += n;
		return 1;
	}
	return 0;
}

int json_parse_flat(const char *s, size_t len, json_obj *out, char *err, size_t errlen)
{
	cursor c = {s, len, 0, err, errlen};
	out->n = 0;
	skip_ws(&c);
	if (c.i >= c.len || s[c.i] != '{')
		return fail(&c, "expected an object");
	c.i++;
	skip_ws(&c);
	if (c.i < c.len && s[c.i] == '}') {
		c.i++;
	} else {
		for (;;) {
			if (out->n >= JSON_MAX_FIELDS)
				return fail(&c, "too many fields");
			json_field *f = &out->f[out->n];
			skip_ws(&c);
			if (parse_string(&c, f->key, sizeof(f->key)))
				return -1;
			if (json_get(out, f->key))
				return fail(&c, "duplicate key");
			skip_ws(&c);
			if (c.i >= c.len || s[c.i] != ':')
				return fail(&c, "expected ':'");
			c.i++;
			skip_ws(&c);
			if (c.i >= c.len)
				return fail(&c, "missing value");
			char ch = s[c.i];
			f->str[0] = 0;
			if (ch == '"') {
				f->kind = JV_STR;
				if (parse_string(&c, f->str, sizeof(f->str)))
					return -1;
			} else if (ch == '-' || (ch >= '0' && ch <= '9')) {
				f->kind = JV_NUM;
				if (parse_number(&c, &f->num))
					return -1;
			} else if (match_word(&c, "true")) {
				f->kind = JV_BOOL;
				f->b = 1;
			} else if (match_word(&c, "false")) {
				f->kind = JV_BOOL;
				f->b = 0;
			} else if (match_word(&c, "null")) {
				f->kind = JV_NULL;
			} else if (ch == '{' || ch == '[') {
				return fail(&c, "nested values are not supported");
			} else {
				return fail(&c, "bad value");
			}
			out->n++;
			skip_ws(&c);
			if (c.i < c.len && s[c.i] == ',') {
				c.i++;
				continue;
			}
			if (c.i < c.len && s[c.i] == '}') {
				c.i++;
				break;
			}
			return fail(&c, "expected ',' or '}'");
		}
	}
	skip_ws(&c);
	if (c.i != c.len)
		return fail(&c, "trailing bytes after the object");
	return 0;
}

const json_field *json_get(const json_obj *o, const char *key)
{
	for (int i = 0; i < o->n; i++)
		if (strcmp(o->f[i].key, key) == 0)
			return &o->f[i];
	return NULL;
}

void sb_init(sbuf *b)
{
	b->buf = NULL;
	b->len = b->cap = 0;
	b->oom = 0;
}

void sb_free(sbuf *b)
{
	free(b->buf);
	sb_init(b);
}

void sb_clear(sbuf *b)
{
	b->len = 0;
	b->oom = 0;
	if (b->buf)
		b->buf[0] = 0;
}

static int sb_reserve(sbuf *b, size_t extra)
{
	if (b->oom)
		return -1;
	if (b->len + extra + 1 <= b->cap)
		return 0;
	size_t cap = b->cap ? b->cap : 256;
	while (cap < b->len + extra + 1)
		cap *= 2;
	char *p = realloc(b->buf, cap);
	if (!p) {
		b->oom = 1;
		return -1;
	}
	b->buf = p;
	b->cap = cap;
	return 0;
}

void sb_putn(sbuf *b, const char *s, size_t n)
{
	if (sb_reserve(b, n))
		return;
	memcpy(b->buf + b->len, s, n);
	b->len += n;
	b->buf[b->len] = 0;
}

void sb_puts(sbuf *b, const char *s)
{
	sb_putn(b, s, strlen(s));
}

void sb_printf(sbuf *b, const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	char tmp[256];
	int n = vsnprintf(tmp, sizeof(tmp), fmt, ap);
	va_end(ap);
	if (n < 0)
		return;
	if ((size_t)n < sizeof(tmp)) {
		sb_putn(b, tmp, (size_t)n);
		return;
	}
	if (sb_reserve(b, (size_t)n))
		return;
	va_start(ap, fmt);
	vsnprintf(b->buf + b->len, (size_t)n + 1, fmt, ap);
	va_end(ap);
	b->len += (size_t)n;
}

void sb_json_str(sbuf *b, const char *s)
{
	sb_putn(b, "\"", 1);
	for (; *s; s++) {
		unsigned char ch = (unsigned char)*s;
		if (ch == '"' || ch == '\\') {
			char e[2] = {'\\', (char)ch};
			sb_putn(b, e, 2);
		} else if (ch < 0x20 || ch >= 0x7f) {
			sb_printf(b, "\\u%04x", ch);
		} else {
			sb_putn(b, (const char *)&ch, 1);
		}
	}
	sb_putn(b, "\"", 1);
}
