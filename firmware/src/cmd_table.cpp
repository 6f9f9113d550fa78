// cmd_table.cpp: the command table and its checks (see cmd_table.h).
#include "cmd_table.h"

#include "config.h"

static const int32_t kPosLimit = 10000000;  // |um| a position may be written with
static const int32_t kMaxMs = 600000;
static const int32_t kNone = 1, kNoneHi = 0;  // an empty second range

#define RANGE1(lo, hi) lo, hi, kNone, kNoneHi

static const ArgSpec kArgPolA = {"A", AK_MDEG, true, false, 0, RANGE1(0, 359999)};
static const ArgSpec kArgLedL = {"L", AK_INT, true, false, 0, RANGE1(0, 255)};
static const ArgSpec kArgProjOn = {"ON", AK_INT, true, false, 0, RANGE1(0, 1)};
static const ArgSpec kArgCamC = {"C", AK_INT, true, false, 0, RANGE1(1, 7)};
static const ArgSpec kArgShutD = {"D", AK_INT, true, false, 0, RANGE1(1, kMaxMs)};
static const ArgSpec kArgTrigD = {"D", AK_INT, false, true, 100, RANGE1(1, kMaxMs)};

static const ArgSpec kHomeArgs[] = {
    {"AXES", AK_AXES, false, true, AXIS_BIT_X | AXIS_BIT_Y | AXIS_BIT_P, RANGE1(0, 0)}};
static const ArgSpec kMoveArgs[] = {
    {"X", AK_INT, false, false, 0, RANGE1(-kPosLimit, kPosLimit)},
    {"Y", AK_INT, false, false, 0, RANGE1(-kPosLimit, kPosLimit)},
    {"F", AK_INT, false, false, 0, RANGE1(1000, 250000)}};
static const ArgSpec kPolArgs[] = {kArgPolA};
static const ArgSpec kLedArgs[] = {kArgLedL};
static const ArgSpec kProjArgs[] = {kArgProjOn};
static const ArgSpec kShutArgs[] = {kArgCamC, kArgShutD};
static const ArgSpec kTrigArgs[] = {kArgCamC, kArgTrigD};
static const ArgSpec kWaitArgs[] = {{"D", AK_INT, true, false, 0, RANGE1(1, kMaxMs)}};
static const ArgSpec kCfgArgs[] = {{"K", AK_CFG_KEY, true, false, 0, RANGE1(0, 0)},
                                   {"V", AK_CFG_VALUE, false, false, 0, RANGE1(0, 0)}};
static const ArgSpec kHbArgs[] = {{"T", AK_INT, true, false, 0, 0, 0, 100, 60000}};

static const CommandSpec kCommands[V_COUNT] = {
    {"HELLO", 0, nullptr, 0, false}, {"PING", 0, nullptr, 0, false},
    {"STATUS", 0, nullptr, 0, false}, {"HOME", 1, kHomeArgs, 0, true},
    {"MOVE", 3, kMoveArgs, 0x3, true}, {"POL", 1, kPolArgs, 0, true},
    {"LED", 1, kLedArgs, 0, false},   {"PROJ", 1, kProjArgs, 0, false},
    {"SHUT", 2, kShutArgs, 0, true},  {"TRIG", 2, kTrigArgs, 0, true},
    {"DIST", 0, nullptr, 0, false},   {"SEQ", 0, nullptr, 0, false},
    {"CFG", 2, kCfgArgs, 0, false},   {"HB", 1, kHbArgs, 0, false},
    {"CLEAR", 0, nullptr, 0, false},  {"STOP", 0, nullptr, 0, false},
};

static const SeqOpSpec kOps[OP_COUNT] = {
    {"", 0, nullptr, false},        {"CLR", 0, nullptr, false},    {"RUN", 0, nullptr, true},
    {"POL", 1, kPolArgs, false},    {"LED", 1, kLedArgs, false},   {"PROJ", 1, kProjArgs, false},
    {"SHUT", 2, kShutArgs, false},  {"TRIG", 2, kTrigArgs, false}, {"WAIT", 1, kWaitArgs, false},
};

const CommandSpec &cmd_spec(Verb v) { return kCommands[v]; }
const SeqOpSpec &seq_op_spec(SeqOp op) { return kOps[op]; }

const ArgSpec *cmd_arg_specs(Verb v, SeqOp op, uint8_t *nargs) {
  if (v == V_SEQ) {
    *nargs = kOps[op].nargs;
    return kOps[op].args;
  }
  *nargs = kCommands[v].nargs;
  return kCommands[v].args;
}

bool cmd_is_long(Verb v, SeqOp op) {
  if (v == V_SEQ) return kOps[op].long_running;
  return kCommands[v].long_running;
}

static bool text_eq(const char *name, const char *s, uint8_t len) {
  uint8_t i = 0;
  for (; i < len; ++i)
    if (name[i] != s[i]) return false;
  return name[i] == '\0';
}

Verb cmd_find_verb(const char *s, uint8_t len) {
  for (uint8_t v = 0; v < V_COUNT; ++v)
    if (text_eq(kCommands[v].verb, s, len)) return (Verb)v;
  return V_COUNT;
}

SeqOp cmd_find_op(const char *s, uint8_t len) {
  for (uint8_t op = OP_CLR; op < OP_COUNT; ++op)
    if (text_eq(kOps[op].op, s, len)) return (SeqOp)op;
  return OP_COUNT;
}

static const int32_t kSat = 2147483647;

// Digits s[0..len) into a saturating magnitude; false if empty or non-digit.
static bool parse_digits(const char *s, uint8_t len, int32_t *out) {
  if (len == 0) return false;
  int32_t v = 0;
  for (uint8_t i = 0; i < len; ++i) {
    if (s[i] < '0' || s[i] > '9') return false;
    int32_t d = s[i] - '0';
    v = (v > (kSat - d) / 10) ? kSat : v * 10 + d;
  }
  *out = v;
  return true;
}

bool cmd_parse_int(const char *s, uint8_t len, int32_t *out) {
  bool neg = len > 0 && s[0] == '-';
  int32_t m;
  if (!parse_digits(s + (neg ? 1 : 0), (uint8_t)(len - (neg ? 1 : 0)), &m)) return false;
  *out = neg ? -m : m;
  return true;
}

bool cmd_parse_mdeg(const char *s, uint8_t len, int32_t *out) {
  bool neg = len > 0 && s[0] == '-';
  uint8_t i = neg ? 1 : 0;
  uint8_t dot = i;
  while (dot < len && s[dot] != '.') ++dot;
  int32_t whole;
  if (!parse_digits(s + i, (uint8_t)(dot - i), &whole)) return false;
  int32_t frac = 0;
  if (dot < len) {
    uint8_t nf = (uint8_t)(len - dot - 1);
    if (nf < 1 || nf > 3) return false;
    if (!parse_digits(s + dot + 1, nf, &frac)) return false;
    for (uint8_t k = nf; k < 3; ++k) frac *= 10;
  }
  int32_t m = (whole > (kSat - 999) / 1000) ? kSat : whole * 1000 + frac;
  *out = neg ? -m : m;
  return true;
}

static bool in_ranges(const ArgSpec &a, int32_t v) {
  return (v >= a.lo && v <= a.hi) || (a.lo2 <= a.hi2 && v >= a.lo2 && v <= a.hi2);
}

static bool value_ok(const ArgSpec &a, const char *s, uint8_t len, int32_t *out) {
  switch (a.kind) {
    case AK_INT:
      return cmd_parse_int(s, len, out) && in_ranges(a, *out);
    case AK_MDEG:
      return cmd_parse_mdeg(s, len, out) && in_ranges(a, *out);
    case AK_AXES: {
      if (len == 0) return false;
      uint8_t mask = 0;
      for (uint8_t i = 0; i < len; ++i) {
        uint8_t bit = s[i] == 'X' ? AXIS_BIT_X : s[i] == 'Y' ? AXIS_BIT_Y : s[i] == 'P' ? AXIS_BIT_P : 0;
        if (bit == 0 || (mask & bit)) return false;
        mask |= bit;
      }
      *out = mask;
      return true;
    }
    case AK_CFG_KEY: {
      CfgKey k = config_find(s, len);
      *out = k;
      return k != CFG_COUNT;
    }
    case AK_CFG_VALUE:
      return cmd_parse_int(s, len, out);
  }
  return false;
}

ErrCode cmd_check(Verb v, const char *const *tokens, const uint8_t *tok_len, uint8_t ntok,
                  Request *req) {
  req->verb = v;
  req->op = OP_NONE;
  req->present = 0;
  for (uint8_t i = 0; i < MAX_ARGS; ++i) req->val[i] = 0;
  uint8_t first = 0;
  if (v == V_SEQ) {
    if (ntok == 0) return E_MISSING_ARG;
    for (uint8_t i = 0; i < tok_len[0]; ++i)
      if (tokens[0][i] == '=') return E_UNKNOWN_ARG;
    SeqOp op = cmd_find_op(tokens[0], tok_len[0]);
    if (op == OP_COUNT) return E_UNKNOWN_ARG;
    req->op = op;
    first = 1;
  }
  uint8_t nargs;
  const ArgSpec *specs = cmd_arg_specs(v, req->op, &nargs);
  for (uint8_t i = 0; i < nargs; ++i)
    if (specs[i].has_default) req->val[i] = specs[i].def;
  for (uint8_t t = first; t < ntok; ++t) {
    const char *s = tokens[t];
    uint8_t len = tok_len[t], eq = 0;
    while (eq < len && s[eq] != '=') ++eq;
    if (eq == len) return E_UNKNOWN_ARG;  // a bare word where KEY=VALUE is needed
    uint8_t idx = 0;
    while (idx < nargs && !text_eq(specs[idx].key, s, eq)) ++idx;
    if (idx == nargs || (req->present & (1u << idx))) return E_UNKNOWN_ARG;
    int32_t value = 0;
    if (!value_ok(specs[idx], s + eq + 1, (uint8_t)(len - eq - 1), &value)) return E_BAD_VALUE;
    req->val[idx] = value;
    req->present |= (uint8_t)(1u << idx);
  }
  for (uint8_t i = 0; i < nargs; ++i)
    if (specs[i].required && !(req->present & (1u << i))) return E_MISSING_ARG;
  uint8_t one_of = v == V_SEQ ? 0 : kCommands[v].one_of_mask;
  if (one_of && !(req->present & one_of)) return E_MISSING_ARG;
  if (v == V_CFG && (req->present & 2)) {
    const CfgKeySpec &k = config_spec((CfgKey)req->val[0]);
    if (req->val[1] < k.lo || req->val[1] > k.hi) return E_BAD_VALUE;
  }
  return E_OK;
}
