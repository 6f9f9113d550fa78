// test_motion_plan.cpp: trapezoid step profiles: the ramp table, exact step
// counts, shapes, peak rates, early stops, coordinated lines and units.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "motion_plan.h"
#include "motion_ramp_table.h"

static std::vector<uint16_t> intervals(const AxisProfile &p) {
  std::vector<uint16_t> v;
  for (uint32_t i = 0; i < p.n; ++i) v.push_back(profile_interval(p, i));
  return v;
}

static double total_s(const std::vector<uint16_t> &v) {
  double t = 0;
  for (uint16_t c : v) t += c;
  return t / PLAN_TICK_HZ;
}

TEST_CASE("ramp table: every entry is round(65535 (sqrt r - sqrt(r-1)))") {
  for (uint32_t r = 1; r <= RAMP_TABLE_N; ++r)
    CHECK(kRampD[r - 1] == (uint16_t)std::lround(65535.0 * (std::sqrt((double)r) - std::sqrt(r - 1.0))));
}

TEST_CASE("trapezoid: n steps exactly, symmetric, ramps monotone, cruise at vmax") {
  // 150 mm/s, 500 mm/s^2 on X: 12000 steps/s, 40000 steps/s^2; 200 mm move.
  AxisProfile p;
  profile_setup(&p, 16000, 1, 1, 12000, 40000);
  auto v = intervals(p);
  REQUIRE(v.size() == 16000);
  for (size_t i = 0; i < v.size(); ++i) CHECK(v[i] == v[v.size() - 1 - i]);
  for (size_t i = 1; i < v.size() / 2; ++i) REQUIRE(v[i] <= v[i - 1] + 1);  // table rounding only
  uint16_t cmin = *std::min_element(v.begin(), v.end());
  CHECK(cmin == p.cmin);
  // Intervals are whole 0.5 us ticks: 2 MHz / 167 = 11976 steps/s.
  CHECK(std::fabs((double)PLAN_TICK_HZ / cmin - 12000.0) < 12000.0 * 0.004);
  // Accelerating distance v^2 / (2a) = 1800 steps.
  CHECK(p.r_cruise > 1700);
  CHECK(p.r_cruise < 1900);
  // Duration of an ideal trapezoid: d/v + v/a = 16000/12000 + 0.3 s.
  CHECK(std::fabs(total_s(v) - (16000.0 / 12000.0 + 0.3)) < 0.01);
}

TEST_CASE("triangle: a short move never reaches cruise and peaks in the middle") {
  AxisProfile p;
  profile_setup(&p, 400, 1, 1, 12000, 40000);
  CHECK(p.r_cruise > 200);
  auto v = intervals(p);
  auto it = std::min_element(v.begin(), v.end());
  size_t mid = (size_t)(it - v.begin());
  CHECK(mid >= 198);
  CHECK(mid <= 201);
  // Ideal peak sqrt(a d) = sqrt(40000 * 400) = 4000 steps/s.
  CHECK(std::fabs((double)PLAN_TICK_HZ / *it - 4000.0) < 4000.0 * 0.02);
  // Ideal duration 2 sqrt(d / a) = 0.2 s.
  CHECK(std::fabs(total_s(v) - 0.2) < 0.004);
}

TEST_CASE("peak rate: 250 mm/s gives exactly the 20 kHz floor interval") {
  AxisProfile p;
  profile_setup(&p, 200000, 1, 1, 20000, 400000);
  CHECK(p.cmin == PLAN_MIN_INTERVAL);
  CHECK(profile_interval(p, 100000) == PLAN_MIN_INTERVAL);
  AxisProfile q;
  profile_setup(&q, 1000, 1, 1, 1000000, 400000);  // asked faster than the floor
  for (uint32_t i = 0; i < q.n; ++i) REQUIRE(profile_interval(q, i) >= PLAN_MIN_INTERVAL);
}

TEST_CASE("slow accelerations clamp to the 16-bit timer, never overflow") {
  AxisProfile p;
  profile_setup(&p, 5000, 1, 1, 80, 800);
  for (uint32_t i = 0; i < p.n; ++i) REQUIRE(profile_interval(p, i) >= p.cmin);
  CHECK(profile_interval(p, 0) == PLAN_MAX_INTERVAL);
  AxisProfile q;
  profile_setup(&q, 3, 1, 100000, 12000, 40000);  // a tiny share of a long diagonal
  CHECK(profile_interval(q, 0) == PLAN_MAX_INTERVAL);
}

TEST_CASE("early stop: decelerates from the present speed, no step lost or added") {
  AxisProfile p;
  profile_setup(&p, 16000, 1, 1, 12000, 40000);
  for (uint32_t at : {0u, 1u, 10u, 900u, 1800u, 5000u, 15000u, 15999u}) {
    AxisProfile q = p;
    q.n = profile_stop_n(p, at);
    CHECK(q.n >= at);
    CHECK(q.n <= p.n);
    if (at < q.n) {
      // The interval just after the stop request equals the one the
      // unstopped profile had (no jump in speed), and the rest only slows.
      CHECK(profile_interval(q, at) == profile_interval(p, at));
      for (uint32_t i = at + 1; i < q.n; ++i) REQUIRE(profile_interval(q, i) + 1 >= profile_interval(q, i - 1));
      CHECK(profile_interval(q, q.n - 1) == profile_interval(p, 0));
    }
  }
}

TEST_CASE("coordinated line: both axes end together within 1 %") {
  // 150 mm in X, 80 mm in Y at 150 mm/s path speed.
  int32_t dx = 12000, dy = 6400;
  uint32_t path = isqrt64((uint64_t)dx * dx + (uint64_t)dy * dy);
  AxisProfile px, py;
  profile_setup(&px, dx, dx, path, 12000, 40000);
  profile_setup(&py, dy, dy, path, 12000, 40000);
  double tx = total_s(intervals(px)), ty = total_s(intervals(py));
  CHECK(std::fabs(tx - ty) < 0.01 * tx);
  // Path time of an ideal trapezoid: L/v + v/a with L = 13600 steps.
  CHECK(std::fabs(tx - (13600.0 / 12000.0 + 0.3)) < 0.02);
}

TEST_CASE("units: nearest step in, rounded down out") {
  CHECK(um_to_steps(150000) == 12000);
  CHECK(um_to_steps(6) == 0);
  CHECK(um_to_steps(7) == 1);
  CHECK(steps_to_um(1) == 12);
  CHECK(steps_to_um(-1) == -13);
  CHECK(mdeg_to_steps(45000) == 1200);
  CHECK(mdeg_to_steps(90000) == 2400);
  CHECK(mdeg_to_steps(18) == 0);
  CHECK(mdeg_to_steps(19) == 1);
  CHECK(steps_to_mdeg(1) == 37);
  CHECK(um_rate_to_steps(150000) == 12000);
}

TEST_CASE("polarizer backlash: down-turns go 53 steps below first, up-turns go straight") {
  CHECK(pol_first_waypoint(0, 2400) == 2400);
  CHECK(pol_first_waypoint(2400, 2400) == 2400);
  CHECK(pol_first_waypoint(2400, 0) == -53);
  // 350 deg -> 10 deg turns down to 8 deg, then up.
  int32_t wp = pol_first_waypoint(mdeg_to_steps(350000), mdeg_to_steps(10000));
  CHECK(wp == mdeg_to_steps(10000) - 53);
  CHECK(std::abs(steps_to_mdeg(wp) - 8000) < 40);
}
