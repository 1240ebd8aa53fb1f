# arduino-mk build of the sketch for AVR boards (run from firmware/ballplate_fw via
# `make -C firmware avr`; BOARD=mega for a Mega 2560, default uno).
ARDUINO_LIBS = SPI
# the image is build/avr-BOARD/ballplate_fw.hex (arduino-mk would name it after the folder's path)
TARGET = ballplate_fw
# PROFILE=1: profile pins for simavr; PINS=digitalwrite: the step ISR through digitalWrite (a measurement)
VARIANT_SUFFIX :=
ifeq ($(PROFILE),1)
  CPPFLAGS += -DBP_PROFILE
  VARIANT_SUFFIX := $(VARIANT_SUFFIX)-profile
endif
ifeq ($(PINS),digitalwrite)
  CPPFLAGS += -DBP_PINS_DIGITALWRITE
  VARIANT_SUFFIX := $(VARIANT_SUFFIX)-digitalwrite
endif
OBJDIR = ../build/avr-$(or $(BOARD),uno)$(VARIANT_SUFFIX)
LOCAL_CPP_SRCS = $(wildcard src/core/*.cpp)
CXXFLAGS_STD = -std=gnu++11
# Our own code's warnings are errors (the Arduino core keeps arduino-mk's flags).
OUR_WARN := -Wextra -Werror
$(OBJDIR)/ballplate_fw.ino.o: CXXFLAGS += $(OUR_WARN)
$(OBJDIR)/src/core/%.cpp.o: CXXFLAGS += $(OUR_WARN)
include ../board.mk
