// distance.h: the two Panasonic HG-C1400 laser distance sensors on A3 and A4
// (analog output 0-5 V across 400 +/- 200 mm), sampled in the background
// without blocking: each loop pass collects a finished conversion and starts
// the next, alternating the channels; DIST reports the mean of the last 16.
//
// All functions run in the loop.
#pragma once
#include <stdint.h>

void distance_init();
void distance_poll();
// Mean raw ADC value (0-1023, rounded) of sensor 0 or 1.
uint16_t distance_raw(uint8_t sensor);
// Distance in um: 200000 + a * 400000 / 1023, rounded down.
int32_t distance_um_from_raw(uint16_t a);
