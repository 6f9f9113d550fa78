# firmware/sim: the simavr harness (paintscan-sim) and its AVR test program.
# Debian: libsimavr-dev, libelf-dev, gcc-avr, avr-libc.
BUILD    := build
SIM      := $(BUILD)/paintscan-sim
TESTPROG := $(BUILD)/testprog.elf

CC       ?= cc
CFLAGS   ?= -O2 -g
SIM_CFLAGS := -std=gnu11 -Wall -Wextra -Werror $(shell pkg-config --cflags simavr simavrparts)
# Static libsimavr: the simulator's hot loop runs ~25 % faster without PLT calls.
SIM_LIBS   := -Wl,-Bstatic -lsimavr -Wl,-Bdynamic -lelf -lpthread -lutil -lm
SRCS     := $(wildcard src/*.c)
OBJS     := $(SRCS:src/%.c=$(BUILD)/%.o)

AVR_CC     := avr-gcc
AVR_CFLAGS := -mmcu=atmega2560 -DF_CPU=16000000UL -Os -std=gnu11 -Wall -Wextra -Werror

.PHONY: all clean
all: $(SIM) $(TESTPROG)

$(BUILD):
	mkdir -p $@

$(BUILD)/%.o: src/%.c $(wildcard src/*.h) | $(BUILD)
	$(CC) $(CFLAGS) $(SIM_CFLAGS) -c $< -o $@

$(SIM): $(OBJS)
	$(CC) $(CFLAGS) -o $@ $(OBJS) $(SIM_LIBS)

$(TESTPROG): testprog/testprog.c | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -o $@ $<

clean:
	rm -rf $(BUILD)
