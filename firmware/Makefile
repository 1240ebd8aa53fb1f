# ballplate firmware: host unit tests, the host library for the virtual rig, the AVR image.
#   make -C firmware test     build and run the host unit tests (+ fuzz, ASan/UBSan)
#   make -C firmware fuzz-bench   build/host/fuzz_bench: the frame check at scale (bench_frame_check.py)
#   make -C firmware lib      build/host/libbpcore.so (Python's virtual rig loads it)
#   make -C firmware avr      build the sketch for an Uno R3 with arduino-mk (BOARD=mega for a Mega 2560)
#   make -C firmware simavr   the simavr harness that runs the AVR image on a pty
#   make -C firmware bundle   a self-contained copy of the sketch for arduino-cli
#   make -C firmware passthrough  the Pixy2 UART pass-through sketch (BOARD=mega for a Mega 2560)
CXX ?= g++
BUILD := build/host
CORE_SRC := core/cobs.cpp core/framer.cpp core/motion.cpp core/pixy2.cpp core/firmware.cpp
HOST_SRC := host/pixy2_emulator.cpp host/host_rig.cpp
TEST_SRC := tests/test_main.cpp tests/test_core.cpp tests/test_fuzz.cpp
HDRS := $(wildcard core/*.h host/*.h tests/*.h)
WARN := -Wall -Wextra -Wshadow -Werror
INC := -Icore -Ihost -Itests

.PHONY: test lib avr simavr bundle passthrough clean fuzz-bench

test: $(BUILD)/test_core
	./$(BUILD)/test_core

$(BUILD)/test_core: $(CORE_SRC) $(HOST_SRC) $(TEST_SRC) $(HDRS)
	@mkdir -p $(BUILD)
	$(CXX) -std=c++17 -O1 -g $(WARN) -fsanitize=address,undefined -fno-sanitize-recover=all \
	  $(INC) $(CORE_SRC) $(HOST_SRC) $(TEST_SRC) -o $@

fuzz-bench: $(BUILD)/fuzz_bench

$(BUILD)/fuzz_bench: core/cobs.cpp core/framer.cpp tests/fuzz_bench.cpp $(HDRS)
	@mkdir -p $(BUILD)
	$(CXX) -std=c++17 -O2 $(WARN) $(INC) core/cobs.cpp core/framer.cpp tests/fuzz_bench.cpp -o $@

lib: $(BUILD)/libbpcore.so

$(BUILD)/libbpcore.so: $(CORE_SRC) $(HOST_SRC) host/capi.cpp $(HDRS)
	@mkdir -p $(BUILD)
	$(CXX) -std=c++17 -O2 $(WARN) -fPIC -shared $(INC) $(CORE_SRC) $(HOST_SRC) host/capi.cpp -o $@.$$$$.tmp \
	  && mv $@.$$$$.tmp $@

avr:
	$(MAKE) -C ballplate_fw -f ../avr.mk

passthrough:
	$(MAKE) -C pixy2_passthrough -f ../passthrough.mk

simavr: build/simavr/bp_simavr

build/simavr/bp_simavr: simavr/bp_simavr.c
	@mkdir -p build/simavr
	$(CC) -O2 -Wall -Wextra -I/usr/include/simavr $< -o $@ -lsimavr -lpthread -lutil

bundle:
	rm -rf build/bundle/ballplate_fw && mkdir -p build/bundle/ballplate_fw/src/core
	cp ballplate_fw/ballplate_fw.ino build/bundle/ballplate_fw/
	cp core/*.h core/*.cpp build/bundle/ballplate_fw/src/core/
	@echo "arduino-cli compile --fqbn arduino:renesas_uno:minima build/bundle/ballplate_fw"

clean:
	rm -rf build
