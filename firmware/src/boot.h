// boot.h: boot counter (EEPROM, with a magic) and reset cause (MCUSR).
//
// MCUSR is saved and cleared from .init3, before main() and before the
// watchdog is disabled there, so a watchdog reset cannot loop. boot_init is
// called once from setup(); the getters from the loop.
#pragma once
#include <stdint.h>

void boot_init();
uint32_t boot_count();
// POR, EXT, BOR, WDT, JTAG or UNK (PROTOCOL.md section 6).
const char *boot_reset_cause();
