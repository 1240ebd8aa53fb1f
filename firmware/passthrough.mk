# arduino-mk build of the Pixy2 pass-through sketch (`make -C firmware passthrough`,
# BOARD=mega for a Mega 2560, default uno: SoftwareSerial on D10/D11).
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
ARDUINO_LIBS = SoftwareSerial
OBJDIR = ../build/passthrough-$(BOARD)
CPPFLAGS += -DDECIMAL_DIG=9
include /usr/share/arduino/Arduino.mk
