// json.h: the little JSON the control channel needs.
//
// Requests are flat objects (string keys; string, number, bool or null
// values). Anything else is rejected with a message, never a crash. Replies
// are built with a growable string buffer.
#pragma once

#include <stdarg.h>
#include <stddef.h>

enum { JSON_MAX_FIELDS = 16, JSON_MAX_KEY = 32, JSON_MAX_STR = 256 };

typedef enum { JV_NULL, JV_BOOL, JV_NUM, JV_STR } json_kind;

typedef struct {
	char key[JSON_MAX_KEY];
	json_kind kind;
	int b;
	double num;
	char str[JSON_MAX_STR];
} json_field;

typedef struct {
	json_field f[JSON_MAX_FIELDS];
	int n;
} json_obj;

// Parse one flat JSON object from s[0..len). Returns 0, or -1 with a
// human-readable reason in err.
int json_parse_flat(const char *s, size_t len, json_obj *out, char *err, size_t errlen);

// The field named key, or NULL.
const json_field *json_get(const json_obj *o, const char *key);

// Growable output buffer; on allocation failure it sets oom and drops text.
typedef struct {
	char *buf;
	size_t len, cap;
	int oom;
} sbuf;

void sb_init(sbuf *b);
void sb_free(sbuf *b);
void sb_clear(sbuf *b);
void sb_putn(sbuf *b, const char *s, size_t n);
void sb_puts(sbuf *b, const char *s);
void sb_printf(sbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
// Append s as a quoted JSON string, escaping what must be escaped.
void sb_json_str(sbuf *b, const char *s);
