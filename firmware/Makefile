# ballplate firmware: host unit tests, the host library for the virtual rig, the AVR image.
#   make -C firmware test     build and run the host unit tests (+ fuzz, ASan/UBSan)
#   make -C firmware fuzz-bench   build/host/fuzz_bench: the frame check at scale (bench_frame_check.py)
#   make -C firmware lib      build/host/libbpcore.so (Python's virtual rig loads it)
#   make -C firmware avr      build the sketch for an Uno R3 with arduino-mk (BOARD=mega for a Mega 2560)
#   make -C firmware upload PORT=/dev/ttyACM0 [BOARD=mega]  flash it with avrdude (the command is printed)
#   make -C firmware r4       compile the sketch and the UNO R4 core for the UNO R4 Minima (r4.mk)
#   make -C firmware simavr   the simavr harness that runs the AVR image on a pty
#   make -C firmware optiboot the Uno's bootloader from Debian's source, for flashing a simulated Uno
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

.PHONY: test lib avr upload upload-command r4 simavr optiboot bundle passthrough clean fuzz-bench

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

# Flashing an AVR board through its bootloader with Debian's avrdude (not arduino-mk's `upload`, whose
# sub-make loses `-f ../avr.mk` and stops at "No rule to make target 'reset'"). avrdude's `arduino` and
# `wiring` programmers pulse DTR, which resets the board into its bootloader. Protocol and speed are
# the board's own (arduino-core-avr's boards.txt); PROGRAMMER=usbasp (etc.) for an ISP programmer.
AVR_BOARDS_TXT := /usr/share/arduino/hardware/arduino/avr/boards.txt
ifeq ($(BOARD),mega)
  UPLOAD_MCU := atmega2560
  UPLOAD_KEY := mega.menu.cpu.atmega2560.upload
else
  UPLOAD_MCU := atmega328p
  UPLOAD_KEY := uno.upload
endif
PROGRAMMER ?= $(shell sed -n 's/^$(UPLOAD_KEY).protocol=//p' $(AVR_BOARDS_TXT))
UPLOAD_BAUD ?= $(shell sed -n 's/^$(UPLOAD_KEY).speed=//p' $(AVR_BOARDS_TXT))
AVRDUDE ?= avrdude
UPLOAD_HEX := $(abspath build/avr-$(or $(BOARD),uno)/ballplate_fw.hex)
UPLOAD_CMD = $(AVRDUDE) -p $(UPLOAD_MCU) -c $(PROGRAMMER) -P $(PORT) -b $(UPLOAD_BAUD) -D -U flash:w:$(UPLOAD_HEX):i

upload:
ifeq ($(strip $(PORT)),)
	@echo "make upload: PORT is required, e.g. make -C firmware upload PORT=/dev/ttyACM0 [BOARD=mega]" >&2; exit 2
endif
	@$(MAKE) --no-print-directory avr BOARD=$(or $(BOARD),uno) >/dev/null
	@echo "$(UPLOAD_CMD)"
	@$(UPLOAD_CMD)

# the avrdude command `upload` runs, without building or running anything
upload-command:
	@echo "$(UPLOAD_CMD)"

r4:
	@$(MAKE) --no-print-directory -f r4.mk

passthrough:
	$(MAKE) -C pixy2_passthrough -f ../passthrough.mk

simavr: build/simavr/bp_simavr

build/simavr/bp_simavr: simavr/bp_simavr.c
	@mkdir -p build/simavr
	$(CC) -O2 -Wall -Wextra -I/usr/include/simavr $< -o $@ -lsimavr -lpthread -lutil

# Optiboot (the Uno R3's bootloader: avrdude's `arduino` protocol at 115200 baud) built from the source
# arduino-core-avr ships, so bp_simavr --bootloader can play a whole Uno to avrdude. The prebuilt
# optiboot_atmega328.hex next to it is 532 bytes, built by a newer avr-gcc: it spills past the 512-byte
# boot section (its appStart lands at 0x8004, outside the 32 KB flash). Without the LED flashes at
# reset (LED_START_FLASHES=0) it is 496 bytes and fits, as the upstream build does.
OPTIBOOT_SRC := /usr/share/arduino/hardware/arduino/avr/bootloaders/optiboot
OPTIBOOT := build/optiboot/optiboot_atmega328.hex
optiboot: $(OPTIBOOT)

$(OPTIBOOT): $(OPTIBOOT_SRC)/optiboot.c
	@mkdir -p $(@D)
	avr-gcc -g -Os -fno-inline-small-functions -fno-split-wide-types -mshort-calls -mmcu=atmega328p \
	  -DF_CPU=16000000L -DLED_START_FLASHES=0 -DBAUD_RATE=115200 -Wl,--section-start=.text=0x7e00 \
	  -Wl,--section-start=.version=0x7ffe -Wl,--relax -Wl,--gc-sections -nostartfiles -nostdlib \
	  -I$(OPTIBOOT_SRC) $< -o $(@D)/optiboot_atmega328.elf
	@size=$$(avr-size -A $(@D)/optiboot_atmega328.elf | awk '$$1 == ".text" { print $$2 }'); \
	  if [ "$$size" -gt 510 ]; then echo "optiboot: $$size bytes do not fit the 512-byte boot section" >&2; exit 1; fi
	avr-objcopy -j .text -j .version -O ihex $(@D)/optiboot_atmega328.elf $@

bundle:
	rm -rf build/bundle/ballplate_fw && mkdir -p build/bundle/ballplate_fw/src/core
	cp ballplate_fw/ballplate_fw.ino build/bundle/ballplate_fw/
	cp core/*.h core/*.cpp build/bundle/ballplate_fw/src/core/
	@echo "arduino-cli compile --fqbn arduino:renesas_uno:minima build/bundle/ballplate_fw"

clean:
	rm -rf build
