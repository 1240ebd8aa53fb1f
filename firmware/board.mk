# Board selection and Debian's arduino-mk paths, shared by the AVR builds of both sketches.
# Include it last, after the sketch's own ARDUINO_LIBS / OBJDIR / flags.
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
CPPFLAGS += -DDECIMAL_DIG=9
include /usr/share/arduino/Arduino.mk
