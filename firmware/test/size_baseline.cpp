// size_baseline.cpp: the smallest sketch with the same core and UART set-up
// as the firmware (Serial at 250000 baud, one line out). bench/firmware_size.py
// builds it (`make -C firmware baseline`) as the baseline of its size ratio.
#include <Arduino.h>

void setup() {
  Serial.begin(250000);
  Serial.write("ok\n");
}

void loop() {
  if (Serial.available()) Serial.write((uint8_t)Serial.read());
}
