# firmware/test/Makefile: native tests of the Arduino-free firmware parts
# (parser, motion planner, sequencer) with host g++, doctest and ASan/UBSan,
# then the parser fuzzer. `make -C firmware/test` builds and runs all of it.

CXX      ?= g++
SRC      := ../src
VECTORS  := $(abspath ../../protocol/vectors)
BUILD    := build
SAN      := -fsanitize=address,undefined -fno-sanitize-recover=all
CXXFLAGS := -std=c++11 -O1 -g -Wall -Wextra -Werror -I$(SRC) -I. $(SAN) -DVECTORS_DIR='"$(VECTORS)"'
FUZZ_COUNT ?= 200000
# Objects build in parallel (CI has 2 cores); doctest's main is the slow one.
MAKEFLAGS += -j2

FW_SOURCES   := cmd_table.cpp config.cpp link_parse.cpp link_format.cpp motion_plan.cpp seq_logic.cpp
TEST_SOURCES := test_main.cpp test_parser.cpp test_motion_plan.cpp test_seq_logic.cpp vectors.cpp
FW_OBJ   := $(FW_SOURCES:%.cpp=$(BUILD)/fw_%.o)
TEST_OBJ := $(TEST_SOURCES:%.cpp=$(BUILD)/%.o)
HEADERS  := $(wildcard $(SRC)/*.h) vectors.h

.PHONY: all run clean
all: run

$(BUILD):
	mkdir -p $@

$(BUILD)/fw_%.o: $(SRC)/%.cpp $(HEADERS) | $(BUILD)
	$(CXX) $(CXXFLAGS) -c $< -o $@

$(BUILD)/%.o: %.cpp $(HEADERS) | $(BUILD)
	$(CXX) $(CXXFLAGS) -c $< -o $@

$(BUILD)/native_tests: $(TEST_OBJ) $(FW_OBJ)
	$(CXX) $(CXXFLAGS) -o $@ $^

$(BUILD)/fuzz_parser: $(BUILD)/fuzz_parser.o $(BUILD)/vectors.o $(FW_OBJ)
	$(CXX) $(CXXFLAGS) -o $@ $^

run: $(BUILD)/native_tests $(BUILD)/fuzz_parser
	./$(BUILD)/native_tests
	./$(BUILD)/fuzz_parser $(FUZZ_COUNT) 1

clean:
	rm -rf $(BUILD)
