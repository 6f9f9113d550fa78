// motion_plan.cpp: profile math (see motion_plan.h).
#include "motion_plan.h"

#include "motion_ramp_table.h"

uint32_t isqrt64(uint64_t x) {
  uint64_t r = 0, bit = (uint64_t)1 << 62;
  while (bit > x) bit >>= 2;
  while (bit) {
    if (x >= r + bit) {
      x -= r + bit;
      r = (r >> 1) + bit;
    } else {
      r >>= 1;
    }
    bit >>= 2;
  }
  return (uint32_t)r;
}

uint32_t profile_ramp(const AxisProfile &p, uint32_t r) {
  uint8_t extra = 0;
  while (r > RAMP_TABLE_N) {
    r = (r + 2) >> 2;
    ++extra;
  }
  uint32_t prod = (uint32_t)p.k16 * (uint16_t)RAMP_TABLE_READ(r - 1);
  uint8_t s = (uint8_t)(p.shift + extra);
  return s >= 32 ? 0 : prod >> s;
}

uint16_t profile_interval(const AxisProfile &p, uint32_t i) {
  uint32_t up = i + 1, down = p.n - i;
  uint32_t r = up < down ? up : down;
  if (r >= p.r_cruise) return p.cmin;
  uint32_t c = profile_ramp(p, r);
  if (c < p.cmin) return p.cmin;
  if (c > PLAN_MAX_INTERVAL) return PLAN_MAX_INTERVAL;
  return (uint16_t)c;
}

void profile_setup(AxisProfile *p, uint32_t n, uint32_t num, uint32_t den, uint32_t v, uint32_t a) {
  p->n = n;
  if (num == 0) num = 1;
  // cmin = F / (v * num / den), to the nearest tick
  uint64_t vn = (uint64_t)v * num;
  uint64_t cmin = ((uint64_t)PLAN_TICK_HZ * den + vn / 2) / vn;
  if (cmin < PLAN_MIN_INTERVAL) cmin = PLAN_MIN_INTERVAL;
  if (cmin > PLAN_MAX_INTERVAL) cmin = PLAN_MAX_INTERVAL;
  p->cmin = (uint16_t)cmin;
  // T0^2 = 2 F^2 / (a * num / den); pick k16 = T0 * 2^e in [32768, 65535].
  uint64_t x = (2ULL * PLAN_TICK_HZ * PLAN_TICK_HZ / ((uint64_t)a * num)) * den;
  int8_t e = 0;
  while (x >= (1ULL << 32)) {
    x >>= 2;
    --e;
  }
  while (x < (1ULL << 30) && e < 15) {
    x <<= 2;
    ++e;
  }
  uint32_t k = isqrt64(x);
  if (k > 65535) k = 65535;
  if (16 + e < 0) {  // T0 beyond 2^31 ticks: every ramp interval clamps to the maximum
    p->k16 = 65535;
    p->shift = 0;
  } else {
    p->k16 = (uint16_t)k;
    p->shift = (uint8_t)(16 + e);
  }
  // Smallest ramp index whose interval reaches cmin (binary search; the ramp
  // falls with r). n + 1 when the move never reaches cruise (a triangle).
  uint32_t lo = 1, hi = n + 1;
  while (lo < hi) {
    uint32_t mid = lo + (hi - lo) / 2;
    if (profile_ramp(*p, mid) <= p->cmin)
      hi = mid;
    else
      lo = mid + 1;
  }
  p->r_cruise = lo;
}

uint32_t profile_stop_n(const AxisProfile &p, uint32_t i) {
  if (i >= p.n) return p.n;
  uint32_t r = i + 1;
  if (p.n - i < r) r = p.n - i;
  if (p.r_cruise < r) r = p.r_cruise;
  return i + r;
}

static int32_t floor_div(int32_t a, int32_t b) {
  int32_t q = a / b;
  if ((a % b != 0) && ((a < 0) != (b < 0))) --q;
  return q;
}

// Nearest of a * num / den (no ties occur: den is odd and num even).
static int32_t round_div(int32_t a, int32_t num, int32_t den) {
  int64_t x = (int64_t)a * num;
  int64_t h = den / 2;
  return (int32_t)(x >= 0 ? (x + h) / den : -((-x + h) / den));
}

int32_t um_to_steps(int32_t um) { return round_div(um, 2, 25); }
int32_t steps_to_um(int32_t steps) { return floor_div(steps * 25, 2); }
int32_t mdeg_to_steps(int32_t mdeg) { return round_div(mdeg, 2, 75); }
int32_t steps_to_mdeg(int32_t steps) { return floor_div(steps * 75, 2); }
uint32_t um_rate_to_steps(uint32_t um_per_s) { return (uint32_t)((uint64_t)um_per_s * 2 / 25); }

int32_t pol_first_waypoint(int32_t from, int32_t to) {
  return to < from ? to - POL_BACKLASH_STEPS : to;
}
