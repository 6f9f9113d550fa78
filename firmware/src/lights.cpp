// lights.cpp: lights and their on-time limits (see lights.h).
#include "lights.h"

#include <Arduino.h>

#include "board_pins.h"
#include "clock.h"
#include "config.h"
#include "link.h"
#include "safety.h"

static const char *const kWhy[] = {"CMD", "SEQ", "TIMEOUT", "STOP", "HOLD", "RESUME", "HB", "ESTOP"};
static const uint8_t kShutterPins[3] = {PIN_CAM0_SHUTTER, PIN_CAM1_SHUTTER, PIN_CAM2_SHUTTER};
static const uint8_t kTriggerPins[3] = {PIN_CAM0_TRIGGER, PIN_CAM1_TRIGGER, PIN_CAM2_TRIGGER};

// Output state, and what was set before a hold (restored by resume).
static uint8_t led, shut_mask, trig_mask;
static bool proj;
static uint8_t held_led;
static bool held_proj, is_held;
static uint64_t led_since, proj_since, cam_since;  // on-timer starts
static uint64_t led_total, proj_total;

static void send_light(const char *src, uint8_t level, LightWhy why) {
  LineWriter w;
  link_begin_event(w, "LIGHT");
  w.key_str("src", src);
  w.key_u32("level", level);
  w.key_str("why", kWhy[why]);
  link_send(w);
}

static void send_cam(const char *name, uint8_t mask, bool on, uint64_t t) {
  LineWriter w;
  link_begin_event_at(w, name, t);
  w.key_u32("cam", mask);
  w.key_u32("on", on ? 1 : 0);
  link_send(w);
}

static void write_led(uint8_t level) { analogWrite(PIN_LED_PANEL, level); }

static void write_cam_pins(const uint8_t *pins, uint8_t mask) {
  for (uint8_t i = 0; i < 3; ++i) digitalWrite(pins[i], (mask >> i) & 1 ? HIGH : LOW);
}

void lights_set_led(uint8_t level, LightWhy why) {
  if (level == led) return;
  uint64_t now = clock_us();
  if (led == 0) led_since = now;
  if (level == 0) led_total += now - led_since;
  led = level;
  write_led(level);
  send_light("LED", level, why);
}

void lights_set_proj(bool on, LightWhy why) {
  if (on == proj) return;
  uint64_t now = clock_us();
  if (on)
    proj_since = now;
  else
    proj_total += now - proj_since;
  proj = on;
  digitalWrite(PIN_PROJECTOR, on ? HIGH : LOW);
  send_light("PROJ", on ? 1 : 0, why);
}

static void cam_timer(uint8_t before) {
  if (before == 0 && (shut_mask | trig_mask)) cam_since = clock_us();
}

// Shutter and trigger lines work alike: `lines` is the mask of that kind that
// is high; the other kind only matters for the shared on-time timer.
static uint64_t set_cam_lines(uint8_t &lines, const uint8_t *pins, const char *event,
                              uint8_t mask, bool on) {
  uint8_t before = shut_mask | trig_mask;
  uint8_t next = on ? (uint8_t)(lines | mask) : (uint8_t)(lines & ~mask);
  uint64_t t = clock_us();
  if (next == lines) return t;
  lines = next;
  write_cam_pins(pins, lines);
  cam_timer(before);
  send_cam(event, mask, on, t);
  return t;
}

uint64_t lights_shutter(uint8_t mask, bool on) {
  return set_cam_lines(shut_mask, kShutterPins, "SHUT", mask, on);
}

uint64_t lights_trigger(uint8_t mask, bool on) {
  return set_cam_lines(trig_mask, kTriggerPins, "TRIG", mask, on);
}

static void cams_forced_off(LightWhy why) {
  if ((shut_mask | trig_mask) == 0) return;
  shut_mask = trig_mask = 0;
  write_cam_pins(kShutterPins, 0);
  write_cam_pins(kTriggerPins, 0);
  send_light("CAM", 0, why);
}

void lights_all_off(LightWhy why) {
  lights_set_led(0, why);
  lights_set_proj(false, why);
  cams_forced_off(why);
}

void lights_poll() {
  uint64_t now = clock_us();
  if (led && now - led_since >= (uint64_t)config_get(CFG_LED_MAX) * 1000u) lights_set_led(0, WHY_TIMEOUT);
  if (proj && now - proj_since >= (uint64_t)config_get(CFG_PROJ_MAX) * 1000u)
    lights_set_proj(false, WHY_TIMEOUT);
  if ((shut_mask | trig_mask) && now - cam_since >= (uint64_t)config_get(CFG_SHUT_MAX) * 1000u)
    cams_forced_off(WHY_TIMEOUT);
}

uint8_t lights_led() { return led; }
bool lights_proj() { return proj; }
uint8_t lights_shutters() { return shut_mask; }
uint8_t lights_triggers() { return trig_mask; }

uint64_t lights_led_on_us() { return led_total + (led ? clock_us() - led_since : 0); }
uint64_t lights_proj_on_us() { return proj_total + (proj ? clock_us() - proj_since : 0); }

// E-stop ISR: pins low through the registers; the loop's stop then sends
// the events (its writes find the state still "on" and report it).
void lights_kill_isr() {
  TCCR4A &= (uint8_t)~(_BV(COM4C1) | _BV(COM4C0));  // disconnect OC4C from the PWM
  PORTH &= (uint8_t)~(_BV(5) | _BV(1) | _BV(0));     // D8 LED, D16/D17 cam 0
  PORTB &= (uint8_t)~_BV(4);                         // D10 projector
  PORTA &= (uint8_t)~(_BV(1) | _BV(3) | _BV(5) | _BV(7));  // cams 1, 2
}

static LightWhy why_of(StopReason r) {
  return r == STOP_ESTOP ? WHY_ESTOP : r == STOP_HEARTBEAT ? WHY_HB : WHY_STOP;
}

static void on_stop(StopReason r) {
  is_held = false;
  lights_all_off(why_of(r));
}

static void on_hold() {
  if (is_held) return;
  is_held = true;
  held_led = led;
  held_proj = proj;
  lights_all_off(WHY_HOLD);
}

static void on_resume() {
  if (!is_held) return;
  is_held = false;
  lights_set_led(held_led, WHY_RESUME);
  lights_set_proj(held_proj, WHY_RESUME);
  // Camera lines stay closed: an interrupted exposure is not reopened.
}

static const SafetyHooks kHooks = {on_stop, on_hold, on_resume};

void lights_init() {
  pinMode(PIN_LED_PANEL, OUTPUT);
  digitalWrite(PIN_LED_PANEL, LOW);
  pinMode(PIN_PROJECTOR, OUTPUT);
  digitalWrite(PIN_PROJECTOR, LOW);
  for (uint8_t i = 0; i < 3; ++i) {
    pinMode(kShutterPins[i], OUTPUT);
    digitalWrite(kShutterPins[i], LOW);
    pinMode(kTriggerPins[i], OUTPUT);
    digitalWrite(kTriggerPins[i], LOW);
  }
  safety_register(&kHooks);
}
