// boot.cpp: boot counter and reset cause (see boot.h).
#include "boot.h"

#include <avr/eeprom.h>
#include <avr/io.h>
#include <avr/wdt.h>

static const uint32_t kMagic = 0x50534331UL;  // "PSC1"
static uint32_t *const kMagicAddr = (uint32_t *)0;
static uint32_t *const kCountAddr = (uint32_t *)4;

uint8_t boot_mcusr __attribute__((section(".noinit")));
static uint32_t count;

// Runs from .init3: before .bss is cleared and constructors run, so the
// reset flags are read before anything can disturb them.
extern "C" void boot_save_mcusr() __attribute__((naked, used, section(".init3")));
extern "C" void boot_save_mcusr() {
  boot_mcusr = MCUSR;
  MCUSR = 0;
  wdt_disable();
}

void boot_init() {
  if (eeprom_read_dword(kMagicAddr) != kMagic) {
    eeprom_write_dword(kCountAddr, 0);
    eeprom_write_dword(kMagicAddr, kMagic);
  }
  count = eeprom_read_dword(kCountAddr) + 1;
  eeprom_write_dword(kCountAddr, count);
}

uint32_t boot_count() { return count; }

const char *boot_reset_cause() {
  // Power-on sets PORF and may leave others set; it takes precedence.
  if (boot_mcusr & (1 << PORF)) return "POR";
  if (boot_mcusr & (1 << BORF)) return "BOR";
  if (boot_mcusr & (1 << EXTRF)) return "EXT";
  if (boot_mcusr & (1 << WDRF)) return "WDT";
  if (boot_mcusr & (1 << JTRF)) return "JTAG";
  return "UNK";
}
