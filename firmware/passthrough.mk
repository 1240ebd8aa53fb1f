# arduino-mk build of the Pixy2 pass-through sketch (`make -C firmware passthrough`,
# BOARD=mega for a Mega 2560, default uno: SoftwareSerial on D10/D11).
ARDUINO_LIBS = SoftwareSerial
TARGET = pixy2_passthrough
OBJDIR = ../build/passthrough-$(BOARD)
include ../board.mk
