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
#if defined(BP_PROFILE) && defined(__AVR_ATmega328P__)
// A0 (PC0) is high while the step ISR runs: simavr's harness times it (bp_simavr --profile C0).
// A1 (PC1) is high while fw.poll() runs (--profile C1).
#define BP_PROFILE_BEGIN PORTC |= _BV(0)
#define BP_PROFILE_END PORTC &= static_cast<uint8_t>(~_BV(0))
#define BP_POLL_BEGIN PORTC |= _BV(1)
#define BP_POLL_END PORTC &= static_cast<uint8_t>(~_BV(1))
#else
#define BP_PROFILE_BEGIN do {} while (0)
#define BP_PROFILE_END do {} while (0)
#define BP_POLL_BEGIN do {} while (0)
#define BP_POLL_END do {} while (0)
#endif
static uint8_t last_dirs = 0xff;

static void start_step_timer() {
#if defined(BP_PROFILE) && defined(__AVR_ATmega328P__)
  DDRC |= _BV(0) | _BV(1);
#endif
  noInterrupts();
  TCCR1A = 0;
  TCCR1B = _BV(WGM12) | _BV(CS11);
  TCNT1 = 0;
  OCR1A = (F_CPU / 8 / bp::TICK_HZ) - 1;
  TIMSK1 = _BV(OCIE1A);
  interrupts();
}

#if defined(__AVR_ATmega328P__)
// Uno: STEP A/B/C = D9 (PB1), D5 (PD5), D3 (PD3); DIR A/B/C = D8 (PB0), D4 (PD4), D2 (PD2).
// Single-instruction port writes (sbi/cbi).
static inline void end_pulses() {
  PORTB &= static_cast<uint8_t>(~_BV(1));
  PORTD &= static_cast<uint8_t>(~(_BV(5) | _BV(3)));
}
static inline void write_dirs(uint8_t d) {
  if (d & 1) PORTB |= _BV(0); else PORTB &= static_cast<uint8_t>(~_BV(0));
  if (d & 2) PORTD |= _BV(4); else PORTD &= static_cast<uint8_t>(~_BV(4));
  if (d & 4) PORTD |= _BV(2); else PORTD &= static_cast<uint8_t>(~_BV(2));
}
static inline void start_pulses(uint8_t m) {
  if (m & 1) PORTB |= _BV(1);
  if (m & 2) PORTD |= _BV(5);
  if (m & 4) PORTD |= _BV(3);
}
#else
// Other AVR boards (Mega 2560): the same pins through the core's port tables.
static inline void pin_write(uint8_t pin, bool high) {
  volatile uint8_t* port = portOutputRegister(digitalPinToPort(pin));
  const uint8_t bit = digitalPinToBitMask(pin);
  if (high) *port |= bit; else *port &= static_cast<uint8_t>(~bit);
}
static inline void end_pulses() { for (uint8_t i = 0; i < 3; ++i) pin_write(kStepPins[i], false); }
static inline void write_dirs(uint8_t d) { for (uint8_t i = 0; i < 3; ++i) pin_write(kDirPins[i], d & (1u << i)); }
static inline void start_pulses(uint8_t m) {
  for (uint8_t i = 0; i < 3; ++i) if (m & (1u << i)) pin_write(kStepPins[i], true);
}
#endif

ISR(TIMER1_COMPA_vect) {
  BP_PROFILE_BEGIN;
  // End the pulses of the previous tick (50 us wide), set directions, then step.
  end_pulses();
  const uint8_t dirs = fw.motion.gen.dir_mask;
  if (dirs != last_dirs) {
    last_dirs = dirs;
    write_dirs(dirs);
  }
  start_pulses(fw.motion.gen.tick());
  // Timer counts since the compare match, x8 cycles: the ISR's latency and cost so far.
  const uint16_t cycles = static_cast<uint16_t>(TCNT1 * 8u);
  if (cycles > isr_cycles_max) isr_cycles_max = cycles;
  BP_PROFILE_END;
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
  BP_POLL_BEGIN;
  fw.poll(micros());
  BP_POLL_END;
  int room = Serial.availableForWrite();
#if !defined(__AVR__)
  // Some USB CDC cores report 0 here without implementing it; they buffer writes anyway.
  if (room <= 0) room = 64;
#endif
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
