// distance.cpp: background ADC sampling (see distance.h).
#include "distance.h"

#include <Arduino.h>

enum : uint8_t { N_AVG = 16 };
static const uint8_t kChannel[2] = {3, 4};  // ADC3 = A3 (PF3), ADC4 = A4 (PF4)

static uint16_t samples[2][N_AVG];
static uint8_t head[2];
static uint8_t current;
static bool converting;

static void start_conversion(uint8_t sensor) {
  ADCSRB &= (uint8_t)~_BV(MUX5);
  ADMUX = (uint8_t)(_BV(REFS0) | kChannel[sensor]);  // AVcc reference
  ADCSRA |= _BV(ADSC);
  converting = true;
}

void distance_init() {
  // wiring.c's init() has enabled the ADC at 125 kHz (prescaler 128).
  start_conversion(0);
}

void distance_poll() {
  if (converting && (ADCSRA & _BV(ADSC))) return;
  uint16_t v = ADC;
  samples[current][head[current]] = v;
  head[current] = (uint8_t)((head[current] + 1) % N_AVG);
  current ^= 1;
  start_conversion(current);
}

uint16_t distance_raw(uint8_t sensor) {
  uint32_t sum = 0;
  for (uint8_t i = 0; i < N_AVG; ++i) sum += samples[sensor][i];
  return (uint16_t)((sum + N_AVG / 2) / N_AVG);
}

int32_t distance_um_from_raw(uint16_t a) { return 200000 + (int32_t)((uint32_t)a * 400000u / 1023u); }
