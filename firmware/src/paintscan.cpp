// paintscan.cpp: setup() and the main loop of the paintscan rig controller.
//
// The loop never waits: each pass reads all received bytes (link), checks
// the e-stop and limits (safety), the heartbeat, the light on-times, one ADC
// conversion, and advances the running request. Steps come from the timer
// ISRs (stepper), so the loop's pass time never shows in the motion.
#include <Arduino.h>
#include <avr/wdt.h>

#include "boot.h"
#include "clock.h"
#include "commands.h"
#include "config.h"
#include "distance.h"
#include "heartbeat.h"
#include "lights.h"
#include "link.h"
#include "motion.h"
#include "polarizer.h"
#include "safety.h"
#include "sequencer.h"
#include "stepper.h"

void setup() {
  // Outputs first, so every light is off within microseconds of reset.
  lights_init();
  stepper_init();
  config_reset();
  boot_init();
  // Stop hooks run in this order: lights, motion, polarizer, sequencer, replies.
  motion_init();
  polarizer_init();
  sequencer_init();
  commands_init();
  safety_init();
  distance_init();
  link_init();
  LineWriter w;
  link_begin_event(w, "BOOT");
  w.key_u32("boot", boot_count());
  w.key_str("reset", boot_reset_cause());
  link_send(w);
  // A hung loop resets the board (lights off at reset); HELLO then shows WDT.
  wdt_enable(WDTO_500MS);
}

void loop() {
  wdt_reset();
  link_poll();
  safety_poll();
  motion_check_limits();
  heartbeat_poll();
  lights_poll();
  distance_poll();
  commands_poll();
}
