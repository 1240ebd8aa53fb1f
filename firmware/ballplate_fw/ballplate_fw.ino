// ballplate firmware: step timing, limits and the watchdog for the 3-RPS ball plate.
// The logic is the portable core in src/core (a link to firmware/core); this sketch is only
// the board layer: the step timer interrupt, pins, the UART and SPI.
//
// Pins as in the paper's sketch: STEP/DIR A = 9/8, B = 5/4, C = 3/2; Pixy2 on the ICSP
// header (SPI). Optional driver enable (active low) on BP_ENABLE_PIN; -1 = not wired.
//
// Uno R4 Minima: arduino-cli compile --fqbn arduino:renesas_uno:minima firmware/ballplate_fw
// Uno R3 / Mega 2560: make -C firmware avr   (arduino-mk, Debian's arduino-core-avr)
#include <Arduino.h>
#include <SPI.h>

#include "src/core/firmware.h"

#ifndef BP_ENABLE_PIN
#define BP_ENABLE_PIN -1
#endif

static const uint8_t kStepPins[3] = {9, 5, 3};
static const uint8_t kDirPins[3] = {8, 4, 2};

class ArduinoBoard : public bp::Board {
 public:
  void set_drivers_enabled(bool on) override {
    if (BP_ENABLE_PIN >= 0) digitalWrite(BP_ENABLE_PIN, on ? LOW : HIGH);
  }
};

class ArduinoSpi : public bp::SpiPort {
 public:
  uint8_t transfer(uint8_t out) override { return SPI.transfer(out); }
};

static ArduinoBoard board;
static ArduinoSpi spi;
static bp::Firmware fw(&board, &spi);
static volatile uint16_t isr_cycles_max = 0;

#if defined(__AVR__)
// Step timer: Timer1 in CTC mode, prescaler 8, 16 MHz / 8 / 100 = 20 kHz.
static volatile uint8_t* step_port[3];
static volatile uint8_t* dir_port[3];
static uint8_t step_bit[3], dir_bit[3];
static uint8_t last_dirs = 0xff;

static void start_step_timer() {
  for (uint8_t i = 0; i < 3; ++i) {
    step_port[i] = portOutputRegister(digitalPinToPort(kStepPins[i]));
    step_bit[i] = digitalPinToBitMask(kStepPins[i]);
    dir_port[i] = portOutputRegister(digitalPinToPort(kDirPins[i]));
    dir_bit[i] = digitalPinToBitMask(kDirPins[i]);
  }
  noInterrupts();
  TCCR1A = 0;
  TCCR1B = _BV(WGM12) | _BV(CS11);
  TCNT1 = 0;
  OCR1A = (F_CPU / 8 / bp::TICK_HZ) - 1;
  TIMSK1 = _BV(OCIE1A);
  interrupts();
}

ISR(TIMER1_COMPA_vect) {
  // End the pulses of the previous tick (50 us wide), set directions, then step.
  for (uint8_t i = 0; i < 3; ++i) *step_port[i] &= static_cast<uint8_t>(~step_bit[i]);
  const uint8_t dirs = fw.motion.gen.dir_mask;
  if (dirs != last_dirs) {
    last_dirs = dirs;
    for (uint8_t i = 0; i < 3; ++i) {
      if (dirs & (1u << i)) *dir_port[i] |= dir_bit[i];
      else *dir_port[i] &= static_cast<uint8_t>(~dir_bit[i]);
    }
  }
  const uint8_t mask = fw.motion.gen.tick();
  for (uint8_t i = 0; i < 3; ++i) {
    if (mask & (1u << i)) *step_port[i] |= step_bit[i];
  }
  // Timer counts since the compare match, x8 cycles: the ISR's cost incl. entry.
  const uint16_t cycles = static_cast<uint16_t>(TCNT1 * 8u);
  if (cycles > isr_cycles_max) isr_cycles_max = cycles;
}

#elif defined(ARDUINO_ARCH_RENESAS)
#include <FspTimer.h>
static FspTimer step_timer;
static uint8_t last_step_mask = 0;
static uint8_t last_dirs = 0xff;

static void step_isr(timer_callback_args_t*) {
  for (uint8_t i = 0; i < 3; ++i) {
    if (last_step_mask & (1u << i)) digitalWrite(kStepPins[i], LOW);
  }
  const uint8_t dirs = fw.motion.gen.dir_mask;
  if (dirs != last_dirs) {
    last_dirs = dirs;
    for (uint8_t i = 0; i < 3; ++i) digitalWrite(kDirPins[i], (dirs & (1u << i)) ? HIGH : LOW);
  }
  last_step_mask = fw.motion.gen.tick();
  for (uint8_t i = 0; i < 3; ++i) {
    if (last_step_mask & (1u << i)) digitalWrite(kStepPins[i], HIGH);
  }
}

static void start_step_timer() {
  uint8_t type = 0;
  int8_t channel = FspTimer::get_available_timer(type);
  step_timer.begin(TIMER_MODE_PERIODIC, type, channel, static_cast<float>(bp::TICK_HZ), 0.0f, step_isr);
  step_timer.setup_overflow_irq();
  step_timer.open();
  step_timer.start();
}
#else
#error "ballplate_fw: add a step timer for this board (AVR and Renesas Uno R4 are supported)"
#endif

void setup() {
  for (uint8_t i = 0; i < 3; ++i) {
    pinMode(kStepPins[i], OUTPUT);
    pinMode(kDirPins[i], OUTPUT);
  }
  if (BP_ENABLE_PIN >= 0) pinMode(BP_ENABLE_PIN, OUTPUT);
  Serial.begin(115200);
  SPI.begin();
  SPI.beginTransaction(SPISettings(2000000, MSBFIRST, SPI_MODE3));
  fw.begin(micros());
  start_step_timer();
}

void loop() {
  const uint32_t t0 = micros();
  uint8_t budget = 64;  // bytes per pass, so a flood cannot starve the planner
  while (budget-- && Serial.available() > 0) fw.on_rx_byte(static_cast<uint8_t>(Serial.read()), micros());
  fw.poll(micros());
  int room = Serial.availableForWrite();
  if (room > 0) {
    uint8_t buf[64];
    const uint16_t n = fw.tx.pop(buf, static_cast<uint16_t>(room > 64 ? 64 : room));
    if (n) Serial.write(buf, n);
  }
  noInterrupts();
  const uint16_t cycles = isr_cycles_max;
  interrupts();
  fw.note_isr_cycles(cycles);
  fw.note_loop_us(micros() - t0);
}
