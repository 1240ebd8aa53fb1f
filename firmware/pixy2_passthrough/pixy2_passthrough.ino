// Pixy2 UART pass-through: the host talks to a Pixy2 wired to this Arduino's UART pins as
// if the camera were on the USB port (`ballplate track --pixy2 /dev/ttyACM0`).
//
// Every byte from USB goes to the Pixy2 and every byte from the Pixy2 goes to USB, at the
// camera's baud rate (PixyMon: Interface -> UART/serial, 19200 by default). Nothing is
// parsed or buffered beyond the UART FIFOs, so the host's packet codec sees exactly what
// the camera sends.
//
// Wiring: Pixy2 TX -> the board's RX pin below, Pixy2 RX -> its TX pin, common ground.
//   Uno R4, Mega 2560, Leonardo: the second hardware UART, Serial1 (Uno R4: D0 RX, D1 TX;
//   Mega: 19 RX1, 18 TX1).
//   Uno R3 / Nano (one hardware UART, used by USB): SoftwareSerial on D10 (RX) and D11 (TX),
//   fine at 19200 baud, not at 115200.

#ifndef PIXY2_BAUD
#define PIXY2_BAUD 19200
#endif

#if defined(HAVE_HWSERIAL1) || defined(ARDUINO_ARCH_RENESAS) || defined(ARDUINO_AVR_LEONARDO)
#define PIXY_PORT Serial1
#else
#include <SoftwareSerial.h>
static SoftwareSerial pixySerial(10, 11);  // RX, TX
#define PIXY_PORT pixySerial
#endif

void setup() {
  Serial.begin(PIXY2_BAUD);
  PIXY_PORT.begin(PIXY2_BAUD);
}

void loop() {
  // move whatever is waiting, both ways; neither direction can starve the other
  int n = Serial.available();
  while (n-- > 0) {
    PIXY_PORT.write((uint8_t)Serial.read());
  }
  n = PIXY_PORT.available();
  while (n-- > 0) {
    Serial.write((uint8_t)PIXY_PORT.read());
  }
}
