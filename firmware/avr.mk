# arduino-mk build of the sketch for AVR boards (run from firmware/ballplate_fw via
# `make -C firmware avr`; BOARD=mega for a Mega 2560, default uno).
ARDUINO_LIBS = SPI
ifeq ($(PROFILE),1)
  CPPFLAGS += -DBP_PROFILE
  OBJDIR = ../build/avr-$(BOARD)-profile
else
  OBJDIR = ../build/avr-$(BOARD)
endif
LOCAL_CPP_SRCS = $(wildcard src/core/*.cpp)
CXXFLAGS_STD = -std=gnu++11
include ../board.mk
