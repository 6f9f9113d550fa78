// board_pins.h: the one pin map of the paintscan controller.
//
// Board: Arduino Mega 2560 (ATmega2560, 16 MHz) with a RAMPS 1.4 shield, the
// common 3D-printer shield, so that the stepper drivers (A4988/DRV8825/TMC2209
// in step/dir mode), endstop headers and MOSFET outputs are off the shelf.
// Arduino pin numbers are given with the AVR port bit, because the step ISR
// drives step pins through the port registers and the simavr harness
// (firmware/sim/) watches the same port bits.
//
// Signal        Arduino  AVR    RAMPS header        Active level
// ------------  -------  -----  ------------------  ------------------------
// X step        54 (A0)  PF0    X driver            rising edge
// X dir         55 (A1)  PF1    X driver            HIGH = +X
// X enable      38       PD7    X driver            LOW = enabled
// X min limit   3        PE5    X-MIN endstop       LOW = switch closed (NO switch to GND, pull-up)
// Y step        60 (A6)  PF6    Y driver            rising edge
// Y dir         61 (A7)  PF7    Y driver            HIGH = +Y
// Y enable      56 (A2)  PF2    Y driver            LOW = enabled
// Y min limit   14       PJ1    Y-MIN endstop       LOW = switch closed
// Pol. step     26       PA4    E0 driver           rising edge
// Pol. dir      28       PA6    E0 driver           HIGH = angle increasing
// Pol. enable   24       PA2    E0 driver           LOW = enabled
// Pol. index    2        PE4    X-MAX endstop       LOW = magnet at index (A3144 Hall, open collector)
// E-stop        19       PD2    Z-MAX endstop       HIGH = stop (NC contact to GND: a cut wire stops too)
// LED panel     8        PH5    D8 MOSFET (OC4C)    PWM duty = level/255
// Projector     10       PB4    D10 MOSFET          HIGH = lamp/output enabled (drives an SSR)
// Cam 0 shutter 16       PH1    AUX-4               HIGH = shutter (optocoupler to remote port)
// Cam 0 trigger 17       PH0    AUX-4               HIGH = focus/wake
// Cam 1 shutter 23       PA1    AUX-4               HIGH = shutter
// Cam 1 trigger 25       PA3    AUX-4               HIGH = focus/wake
// Cam 2 shutter 27       PA5    AUX-4               HIGH = shutter (gloss camera)
// Cam 2 trigger 29       PA7    AUX-4               HIGH = focus/wake
// Distance 1    A3 (57)  PF3    AUX-1               0-5 V analog
// Distance 2    A4 (58)  PF4    AUX-1               0-5 V analog
// Status LED    13       PB7    on-board LED        HIGH = alarm
//
// Cameras 0 and 1 are the 3D module's left and right cameras; camera 2 is the
// gloss camera. The distance meters are two Panasonic HG-C1400 laser
// triangulation sensors (range 400 +/- 200 mm, analog output 0-5 V across the
// range); see firmware/README.md for wiring.
#pragma once

#define PIN_X_STEP 54
#define PIN_X_DIR 55
#define PIN_X_ENABLE 38
#define PIN_X_MIN 3
#define PIN_Y_STEP 60
#define PIN_Y_DIR 61
#define PIN_Y_ENABLE 56
#define PIN_Y_MIN 14
#define PIN_POL_STEP 26
#define PIN_POL_DIR 28
#define PIN_POL_ENABLE 24
#define PIN_POL_INDEX 2
#define PIN_ESTOP 19
#define PIN_LED_PANEL 8
#define PIN_PROJECTOR 10
#define PIN_CAM0_SHUTTER 16
#define PIN_CAM0_TRIGGER 17
#define PIN_CAM1_SHUTTER 23
#define PIN_CAM1_TRIGGER 25
#define PIN_CAM2_SHUTTER 27
#define PIN_CAM2_TRIGGER 29
#define PIN_DIST1 57
#define PIN_DIST2 58
#define PIN_STATUS_LED 13

// Port bits of the signals the ISRs touch directly (must match the table).
#define X_STEP_PORT PORTF
#define X_STEP_BIT 0
#define X_DIR_PORT PORTF
#define X_DIR_BIT 1
#define Y_STEP_PORT PORTF
#define Y_STEP_BIT 6
#define Y_DIR_PORT PORTF
#define Y_DIR_BIT 7
#define POL_STEP_PORT PORTA
#define POL_STEP_BIT 4
#define POL_DIR_PORT PORTA
#define POL_DIR_BIT 6
#define X_MIN_PIN_REG PINE
#define X_MIN_BIT 5
#define Y_MIN_PIN_REG PINJ
#define Y_MIN_BIT 1
#define POL_INDEX_PIN_REG PINE
#define POL_INDEX_BIT 4
#define ESTOP_PIN_REG PIND
#define ESTOP_BIT 2
