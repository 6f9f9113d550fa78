// cmd_table.h: the command table of PROTOCOL.md section 7 as data, and the
// check of a tokenised request against it. Arduino-free (host g++ tests it).
//
// Called from the loop only (through link_parse_line), never from an ISR.
#pragma once
#include <stdint.h>

#include "proto_codes.h"

// Verbs in table order: HELLO's cmds= lists them in this order.
enum Verb : uint8_t {
  V_HELLO,
  V_PING,
  V_STATUS,
  V_HOME,
  V_MOVE,
  V_POL,
  V_LED,
  V_PROJ,
  V_SHUT,
  V_TRIG,
  V_DIST,
  V_SEQ,
  V_CFG,
  V_HB,
  V_CLEAR,
  V_STOP,
  V_COUNT
};

// Operation words of SEQ.
enum SeqOp : uint8_t { OP_NONE, OP_CLR, OP_RUN, OP_POL, OP_LED, OP_PROJ, OP_SHUT, OP_TRIG, OP_WAIT, OP_COUNT };

enum ArgKind : uint8_t {
  AK_INT,        // -?[0-9]+ within the ranges
  AK_MDEG,       // degrees with <= 3 decimals, stored and ranged in mdeg
  AK_AXES,       // non-empty subset of X, Y, P without repeats; stored as a bit mask
  AK_CFG_KEY,    // one of the CFG key names; stored as the key index
  AK_CFG_VALUE,  // integer whose range is that of the CFG key K=
};

// Axis bits of AK_AXES values.
enum : uint8_t { AXIS_BIT_X = 1, AXIS_BIT_Y = 2, AXIS_BIT_P = 4 };

struct ArgSpec {
  const char *key;
  ArgKind kind;
  bool required;
  bool has_default;
  int32_t def;
  int32_t lo, hi;    // inclusive range
  int32_t lo2, hi2;  // second inclusive range, unused when lo2 > hi2
};

enum : uint8_t { MAX_ARGS = 3 };

struct CommandSpec {
  const char *verb;
  uint8_t nargs;
  const ArgSpec *args;
  uint8_t one_of_mask;  // bits of args of which at least one must be given (0: none)
  bool long_running;
};

struct SeqOpSpec {
  const char *op;
  uint8_t nargs;
  const ArgSpec *args;
  bool long_running;
};

// A request checked against the table. val[i] belongs to the i-th ArgSpec of
// the command (or of the SEQ op); absent args hold their default (or 0).
struct Request {
  uint16_t id;
  Verb verb;
  SeqOp op;
  uint8_t present;  // bit i: arg i was given
  int32_t val[MAX_ARGS];
};

const CommandSpec &cmd_spec(Verb v);
const SeqOpSpec &seq_op_spec(SeqOp op);
// Arg specs and count of a request (of its SEQ op for SEQ).
const ArgSpec *cmd_arg_specs(Verb v, SeqOp op, uint8_t *nargs);
bool cmd_is_long(Verb v, SeqOp op);

// Case-sensitive lookups on upper-case text (len bytes, not terminated).
// Return V_COUNT / OP_COUNT when unknown.
Verb cmd_find_verb(const char *s, uint8_t len);
SeqOp cmd_find_op(const char *s, uint8_t len);

// Check the upper-case argument tokens of a request (PROTOCOL.md 2.3 order:
// arguments left to right, E7 for an unknown or repeated key or a bare word,
// E6 for a bad value; then E5 for a missing one; then CFG V= range, E6).
// tokens[i] points at token i (tok_len[i] bytes). Fills req->op, present, val.
ErrCode cmd_check(Verb v, const char *const *tokens, const uint8_t *tok_len, uint8_t ntok,
                  Request *req);

// Value parsers, exposed for tests. Return false if the text has the wrong form.
// Integers saturate at +-2^31-1 (so huge values fail every range).
bool cmd_parse_int(const char *s, uint8_t len, int32_t *out);
bool cmd_parse_mdeg(const char *s, uint8_t len, int32_t *out);
