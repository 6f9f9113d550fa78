// clock.h: the firmware clock of every t= field, a 64-bit microsecond count
// since boot extended from micros(), so it never wraps.
//
// clock_us is called from the loop only (it must run at least once every
// 71 minutes, which the loop does thousands of times a second).
#pragma once
#include <stdint.h>

uint64_t clock_us();
