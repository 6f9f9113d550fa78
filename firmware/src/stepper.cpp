// stepper.cpp: timer ISRs and step generation (see stepper.h).
#include "stepper.h"

#include <Arduino.h>
#include <util/atomic.h>

#include "board_pins.h"

struct Axis {
  AxisProfile prof;
  volatile uint32_t i;     // steps made in this move
  volatile int32_t pos;    // steps from home
  volatile uint16_t next;  // interval before the next step
  volatile int8_t dir;
  volatile StepMode mode;
  volatile bool busy;
  volatile StepEnd end;
  volatile bool guard;
};

static Axis axes[AX_COUNT];
static volatile char limit_hit;

static inline bool x_min_closed() { return (X_MIN_PIN_REG & (1 << X_MIN_BIT)) == 0; }
static inline bool y_min_closed() { return (Y_MIN_PIN_REG & (1 << Y_MIN_BIT)) == 0; }
static inline bool pol_index() { return (POL_INDEX_PIN_REG & (1 << POL_INDEX_BIT)) == 0; }

bool stepper_switch(AxisId ax) {
  return ax == AX_X ? x_min_closed() : ax == AX_Y ? y_min_closed() : pol_index();
}

// An idle timer is parked at TOP = 0xFFFF: with a compare value of 0 a CTC
// timer would match every tick, which costs nothing on silicon but makes
// simavr evaluate the compare unit millions of times a second.
static inline void timer_off(AxisId ax) {
  if (ax == AX_X) { TIMSK1 &= (uint8_t)~_BV(OCIE1A); OCR1A = 0xFFFF; }
  if (ax == AX_Y) { TIMSK3 &= (uint8_t)~_BV(OCIE3A); OCR3A = 0xFFFF; }
  if (ax == AX_P) { TIMSK5 &= (uint8_t)~_BV(OCIE5A); OCR5A = 0xFFFF; }
}

static inline void finish(Axis &a, AxisId ax, StepEnd why) {
  timer_off(ax);
  a.busy = false;
  a.end = why;
}

void stepper_halt_all_isr() {
  for (uint8_t k = 0; k < AX_COUNT; ++k)
    if (axes[k].busy) finish(axes[k], (AxisId)k, SE_HALTED);
}

// One step of axis a. Switches are read before the step, so they describe
// the carriage at a.pos; a seek makes at least one step, so it stops on the
// first step *after* its start at which the switch changes.
#define STEP_ISR(VECT, AX, OCR, PORT, BIT, SWITCH_FN)                          \
  ISR(VECT) {                                                                  \
    Axis &a = axes[AX];                                                        \
    bool sw = SWITCH_FN();                                                     \
    if (a.i > 0 && ((a.mode == SM_UNTIL_CLOSED && sw) || (a.mode == SM_UNTIL_OPEN && !sw))) { \
      finish(a, AX, SE_SWITCH);                                                \
      return;                                                                  \
    }                                                                          \
    if (AX != AX_P && a.mode == SM_NORMAL && a.guard && sw && a.pos > 0) {     \
      limit_hit = AX == AX_X ? 'X' : 'Y';                                      \
      stepper_halt_all_isr();                                                  \
      return;                                                                  \
    }                                                                          \
    OCR = a.next - 1; /* CTC counts 0..OCR: a period is OCR + 1 ticks */       \
    PORT |= _BV(BIT);                                                          \
    a.pos += a.dir;                                                            \
    uint32_t i = a.i + 1;                                                      \
    a.i = i;                                                                   \
    if (i >= a.prof.n) {                                                       \
      finish(a, AX, SE_DONE);                                                  \
    } else {                                                                   \
      a.next = profile_interval(a.prof, i);                                    \
    }                                                                          \
    PORT &= (uint8_t)~_BV(BIT);                                                \
  }

STEP_ISR(TIMER1_COMPA_vect, AX_X, OCR1A, X_STEP_PORT, X_STEP_BIT, x_min_closed)
STEP_ISR(TIMER3_COMPA_vect, AX_Y, OCR3A, Y_STEP_PORT, Y_STEP_BIT, y_min_closed)
STEP_ISR(TIMER5_COMPA_vect, AX_P, OCR5A, POL_STEP_PORT, POL_STEP_BIT, pol_index)

void stepper_init() {
  const uint8_t outs[] = {PIN_X_STEP, PIN_X_DIR, PIN_X_ENABLE, PIN_Y_STEP,   PIN_Y_DIR,
                          PIN_Y_ENABLE, PIN_POL_STEP, PIN_POL_DIR, PIN_POL_ENABLE};
  for (uint8_t k = 0; k < sizeof(outs); ++k) {
    pinMode(outs[k], OUTPUT);
    digitalWrite(outs[k], LOW);
  }
  pinMode(PIN_X_MIN, INPUT_PULLUP);
  pinMode(PIN_Y_MIN, INPUT_PULLUP);
  pinMode(PIN_POL_INDEX, INPUT_PULLUP);
  // CTC on OCRnA, prescaler 8: 2 MHz. Interrupts stay off until a move.
  TCCR1A = 0;
  TCCR1B = _BV(WGM12) | _BV(CS11);
  TCCR3A = 0;
  TCCR3B = _BV(WGM32) | _BV(CS31);
  TCCR5A = 0;
  TCCR5B = _BV(WGM52) | _BV(CS51);
  OCR1A = 0xFFFF;
  OCR3A = 0xFFFF;
  OCR5A = 0xFFFF;
  stepper_enable(true);
}

void stepper_enable(bool on) {
  uint8_t level = on ? LOW : HIGH;
  digitalWrite(PIN_X_ENABLE, level);
  digitalWrite(PIN_Y_ENABLE, level);
  digitalWrite(PIN_POL_ENABLE, level);
}

void stepper_start(AxisId ax, int8_t dir, const AxisProfile &p, StepMode mode) {
  Axis &a = axes[ax];
  if (p.n == 0) {
    a.end = SE_DONE;
    return;
  }
  bool up = dir > 0;
  if (ax == AX_X) {
    if (up) X_DIR_PORT |= _BV(X_DIR_BIT); else X_DIR_PORT &= (uint8_t)~_BV(X_DIR_BIT);
  } else if (ax == AX_Y) {
    if (up) Y_DIR_PORT |= _BV(Y_DIR_BIT); else Y_DIR_PORT &= (uint8_t)~_BV(Y_DIR_BIT);
  } else {
    if (up) POL_DIR_PORT |= _BV(POL_DIR_BIT); else POL_DIR_PORT &= (uint8_t)~_BV(POL_DIR_BIT);
  }
  uint16_t first = profile_interval(p, 0);
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    a.prof = p;
    a.i = 0;
    a.dir = up ? 1 : -1;
    a.mode = mode;
    a.end = SE_NONE;
    a.busy = true;
    a.next = first;
    // The first compare makes step 0 after `first` ticks (>= 100 = 50 us,
    // which is also the direction set-up time the drivers get).
    if (ax == AX_X) {
      TCNT1 = 0;
      OCR1A = first - 1;
      TIFR1 = _BV(OCF1A);
      TIMSK1 |= _BV(OCIE1A);
    } else if (ax == AX_Y) {
      TCNT3 = 0;
      OCR3A = first - 1;
      TIFR3 = _BV(OCF3A);
      TIMSK3 |= _BV(OCIE3A);
    } else {
      TCNT5 = 0;
      OCR5A = first - 1;
      TIFR5 = _BV(OCF5A);
      TIMSK5 |= _BV(OCIE5A);
    }
  }
}

bool stepper_busy(AxisId ax) { return axes[ax].busy; }
StepEnd stepper_end(AxisId ax) { return axes[ax].end; }

int32_t stepper_pos(AxisId ax) {
  int32_t p;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { p = axes[ax].pos; }
  return p;
}

void stepper_set_pos(AxisId ax, int32_t steps) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { axes[ax].pos = steps; }
}

void stepper_decel(AxisId ax) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    Axis &a = axes[ax];
    if (a.busy) {
      a.mode = SM_NORMAL;
      a.prof.n = profile_stop_n(a.prof, a.i);
      if (a.i >= a.prof.n) finish(a, ax, SE_HALTED);
    }
  }
}

void stepper_halt(AxisId ax) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (axes[ax].busy) finish(axes[ax], ax, SE_HALTED);
  }
}

void stepper_guard(AxisId ax, bool on) { axes[ax].guard = on; }

char stepper_take_limit_hit() {
  char c;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    c = limit_hit;
    limit_hit = 0;
  }
  return c;
}
