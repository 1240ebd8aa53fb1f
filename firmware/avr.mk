# arduino-mk build of the sketch for AVR boards (run from firmware/ballplate_fw via
# `make -C firmware avr`; BOARD=mega for a Mega 2560, default uno).
BOARD ?= uno
ifeq ($(BOARD),mega)
  BOARD_TAG = mega
  BOARD_SUB = atmega2560
else
  BOARD_TAG = uno
endif
ARDUINO_DIR = /usr/share/arduino
ARDMK_DIR = /usr/share/arduino
AVR_TOOLS_DIR = /usr
ARDUINO_LIBS = SPI
ifeq ($(PROFILE),1)
  CPPFLAGS += -DBP_PROFILE
  OBJDIR = ../build/avr-$(BOARD)-profile
else
  OBJDIR = ../build/avr-$(BOARD)
endif
LOCAL_CPP_SRCS = $(wildcard src/core/*.cpp)
CPPFLAGS += -DDECIMAL_DIG=9
CXXFLAGS_STD = -std=gnu++11
include /usr/share/arduino/Arduino.mk
