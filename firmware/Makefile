# firmware/Makefile: builds build/paintscan.elf and build/paintscan.hex with
# Debian's avr-gcc and arduino-core-avr, using the flags of the core's
# platform.txt for the Arduino Mega 2560. `make flash PORT=/dev/ttyACM0`
# uploads through the board's bootloader with avrdude.
#
# `make Q=` shows the full commands. SOURCES and DEFINES are parsed by tests/firmware/test_platformio_sync.py,
# which checks that platformio.ini names the same: keep one item per line.

ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR    := $(ARDUINO_AVR)/cores/arduino
VARIANT_DIR := $(ARDUINO_AVR)/variants/mega
BUILD       := build
PORT        ?= /dev/ttyACM0

CC      := avr-gcc
CXX     := avr-g++
AR      := avr-gcc-ar
OBJCOPY := avr-objcopy
SIZE    := avr-size

BUILD_ID := $(shell git rev-parse --short HEAD 2>/dev/null || echo nogit)

SOURCES := \
	src/boot.cpp \
	src/clock.cpp \
	src/cmd_table.cpp \
	src/commands.cpp \
	src/config.cpp \
	src/distance.cpp \
	src/heartbeat.cpp \
	src/lights.cpp \
	src/link.cpp \
	src/link_format.cpp \
	src/link_parse.cpp \
	src/motion.cpp \
	src/motion_plan.cpp \
	src/paintscan.cpp \
	src/polarizer.cpp \
	src/safety.cpp \
	src/seq_logic.cpp \
	src/sequencer.cpp \
	src/stepper.cpp

DEFINES := \
	-DF_CPU=16000000L \
	-DARDUINO=10807 \
	-DARDUINO_AVR_MEGA2560 \
	-DARDUINO_ARCH_AVR \
	-DSERIAL_TX_BUFFER_SIZE=256

MCU      := -mmcu=atmega2560
INCLUDES := -I$(CORE_DIR) -I$(VARIANT_DIR) -Isrc
CFLAGS   := -c -g -Os -w -std=gnu11 -ffunction-sections -fdata-sections -MMD -flto -fno-fat-lto-objects $(MCU) $(DEFINES)
CXXFLAGS := -c -g -Os -w -std=gnu++11 -fpermissive -fno-exceptions -ffunction-sections -fdata-sections \
	-fno-threadsafe-statics -Wno-error=narrowing -MMD -flto $(MCU) $(DEFINES) -DDECIMAL_DIG=__DECIMAL_DIG__
# Our own sources are compiled with warnings (platform.txt's -w silences the core).
PROJECT_CXXFLAGS := $(filter-out -w,$(CXXFLAGS)) -Wall -Wextra -Wno-unused-parameter
Q ?= @
SFLAGS   := -c -g -x assembler-with-cpp -flto -MMD $(MCU) $(DEFINES)
LDFLAGS  := -w -Os -g -flto -fuse-linker-plugin -Wl,--gc-sections $(MCU)

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CPP := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CPP) $(CORE_S))
OBJ      := $(patsubst src/%,$(BUILD)/%.o,$(SOURCES))

FLASH_MAX := 253952
RAM_MAX   := 8192

.PHONY: all clean flash size baseline
all: $(BUILD)/paintscan.hex size

$(BUILD)/core/%.c.o: $(CORE_DIR)/%.c | $(BUILD)/core
	@echo "  CC    core/$*.c"
	$(Q)$(CC) $(CFLAGS) $(INCLUDES) $< -o $@
$(BUILD)/core/%.cpp.o: $(CORE_DIR)/%.cpp | $(BUILD)/core
	@echo "  CXX   core/$*.cpp"
	$(Q)$(CXX) $(CXXFLAGS) $(INCLUDES) $< -o $@
$(BUILD)/core/%.S.o: $(CORE_DIR)/%.S | $(BUILD)/core
	@echo "  AS    core/$*.S"
	$(Q)$(CC) $(SFLAGS) $(INCLUDES) $< -o $@

$(BUILD)/core.a: $(CORE_OBJ)
	@echo "  AR    $@"
	$(Q)rm -f $@
	$(Q)$(AR) rcs $@ $^

# The build id is a define of one object only; its stamp file changes with HEAD.
$(BUILD)/build_id.stamp: FORCE | $(BUILD)
	@echo '$(BUILD_ID)' | cmp -s - $@ || echo '$(BUILD_ID)' > $@
FORCE:

$(BUILD)/commands.cpp.o: $(BUILD)/build_id.stamp
$(BUILD)/commands.cpp.o: EXTRA := -DPAINTSCAN_BUILD_ID='"$(BUILD_ID)"'

$(BUILD)/%.cpp.o: src/%.cpp | $(BUILD)
	@echo "  CXX   src/$*.cpp"
	$(Q)$(CXX) $(PROJECT_CXXFLAGS) $(EXTRA) $(INCLUDES) $< -o $@

$(BUILD)/paintscan.elf: $(OBJ) $(BUILD)/core.a
	@echo "  LD    $@"
	$(Q)$(CC) $(LDFLAGS) -o $@ $(OBJ) $(BUILD)/core.a -L$(BUILD) -lm

$(BUILD)/paintscan.hex: $(BUILD)/paintscan.elf
	@echo "  HEX   $@"
	$(Q)$(OBJCOPY) -O ihex -R .eeprom $< $@

# Flash = .text + .data; RAM = .data + .bss (the stack comes on top).
size: $(BUILD)/paintscan.elf
	@$(SIZE) -A $< | awk -v fmax=$(FLASH_MAX) -v rmax=$(RAM_MAX) \
	  '$$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} \
	   END{printf "flash: %d bytes (%.1f%% of %d)\nram:   %d bytes (%.1f%% of %d)\n", t+d, 100*(t+d)/fmax, fmax, d+b, 100*(d+b)/rmax, rmax}'

# The size baseline of bench/firmware_size.py: core + Serial, nothing else.
baseline: $(BUILD)/baseline.elf
$(BUILD)/baseline.elf: test/size_baseline.cpp $(BUILD)/core.a
	@echo "  LD    $@"
	$(Q)$(CXX) $(PROJECT_CXXFLAGS) $(INCLUDES) $< -o $(BUILD)/baseline.o
	$(Q)$(CC) $(LDFLAGS) -o $@ $(BUILD)/baseline.o $(BUILD)/core.a -lm

flash: $(BUILD)/paintscan.hex
	avrdude -c wiring -p m2560 -b 115200 -D -P $(PORT) -U flash:w:$<:i

$(BUILD) $(BUILD)/core:
	mkdir -p $@

clean:
	rm -rf $(BUILD)

-include $(wildcard $(BUILD)/*.d $(BUILD)/core/*.d)
