// sequencer.h: SEQ on the device: the program, the runner of seq_logic
// wired to the lights and the polarizer, and the STEP/POL events.
//
// All functions run in the loop.
#pragma once
#include <stdint.h>

#include "proto_codes.h"
#include "seq_logic.h"

void sequencer_init();
void sequencer_clear();
ErrCode sequencer_append(const SeqStep &s);  // E14 when full
uint8_t sequencer_size();
// Checks (E14 empty or SHUT/TRIG above shut_max, E10 POL unhomed) and starts.
ErrCode sequencer_run(uint16_t request_id);
// True once the running sequence has ended (lights are off).
bool sequencer_poll();
bool sequencer_running();
uint8_t sequencer_index();
// LED and projector on-time of the last run so far, ms (rounded down).
uint32_t sequencer_led_ms();
uint32_t sequencer_proj_ms();
