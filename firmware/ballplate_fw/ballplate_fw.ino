// ballplate firmware: step timing, limits and the watchdog for the 3-RPS ball plate.
// The logic is the portable core in src/core (a link to firmware/core); this sketch is only
// the board layer: the step timer interrupt, pins, the serial port and SPI.
//
// Pins as in the paper's sketch: STEP/DIR A = 9/8, B = 5/4, C = 3/2; Pixy2 on the ICSP
// header (SPI). Optional driver enable (active low) on BP_ENABLE_PIN; -1 = not wired.
//
// Uno R3 / Mega 2560: make -C firmware avr [BOARD=mega]  (arduino-mk, Debian's arduino-core-avr)
//                     make -C firmware upload PORT=/dev/ttyACM0 [BOARD=mega]  (avrdude)
// Uno R4 Minima:      make -C firmware r4  (arm-none-eabi-g++ with the core's own recipe), or
//                     arduino-cli compile --fqbn arduino:renesas_uno:minima firmware/build/bundle/ballplate_fw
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

// Profile pins for simavr (bp_simavr --profile C0 / C1), AVR Uno profile builds only; no-ops elsewhere.
#if defined(BP_PROFILE) && defined(__AVR_ATmega328P__)
// A0 (PC0) is high while the step ISR runs; A1 (PC1) is high while fw.poll() runs.
#define BP_PROFILE_BEGIN PORTC |= _BV(0)
#define BP_PROFILE_END PORTC &= static_cast<uint8_t>(~_BV(0))
#define BP_POLL_BEGIN PORTC |= _BV(1)
#define BP_POLL_END PORTC &= static_cast<uint8_t>(~_BV(1))
#define BP_PROFILE_PINS_SETUP() (DDRC |= _BV(0) | _BV(1))
#else
#define BP_PROFILE_BEGIN do {} while (0)
#define BP_PROFILE_END do {} while (0)
#define BP_POLL_BEGIN do {} while (0)
#define BP_POLL_END do {} while (0)
#define BP_PROFILE_PINS_SETUP() do {} while (0)
#endif

// The step ISR's pin writes, per board: end_pulses() ends the previous tick's 50 us pulses,
// write_dirs(mask) sets the three DIR pins, start_pulses(mask) raises the STEP pins to step.
#if defined(__AVR__) && defined(BP_PINS_DIGITALWRITE)
// Measurement build (PINS=digitalwrite): the Arduino core's digitalWrite, as a first port to
// a new board would write it, so its cost can be compared with the port writes below.
static inline void end_pulses() { for (uint8_t i = 0; i < 3; ++i) digitalWrite(kStepPins[i], LOW); }
static inline void write_dirs(uint8_t d) {
  for (uint8_t i = 0; i < 3; ++i) digitalWrite(kDirPins[i], (d & (1u << i)) ? HIGH : LOW);
}
static inline void start_pulses(uint8_t m) {
  for (uint8_t i = 0; i < 3; ++i) if (m & (1u << i)) digitalWrite(kStepPins[i], HIGH);
}
static inline void setup_pins() {}
#elif defined(__AVR_ATmega328P__)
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
static inline void setup_pins() {}
#elif defined(__AVR__)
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
static inline void setup_pins() {}
#elif defined(ARDUINO_ARCH_RENESAS)
// UNO R4 (RA4M1): each pin's port and bit from the variant's g_pin_cfg table (D9 = P303,
// D8 = P304, D5 = P102, D4 = P103, D3 = P104, D2 = P105 on the Minima), written through the
// port's PCNTR3 register: one 32-bit store sets (low half) and clears (high half) bits
// atomically, no read-modify-write and no FSP call (the core's digitalWrite goes through
// R_IOPORT_PinWrite in libfsp). The pins were made outputs by pinMode() in setup().
struct FastPin {
  volatile uint32_t* pcntr3;
  uint32_t bit;
};
static FastPin step_pin[3], dir_pin[3];
static inline FastPin fast_pin(uint8_t arduino_pin) {
  const uint16_t port_pin = static_cast<uint16_t>(g_pin_cfg[arduino_pin].pin);
  const uint32_t port = port_pin >> 8;
  R_PORT0_Type* regs = reinterpret_cast<R_PORT0_Type*>(R_PORT0_BASE + port * (R_PORT1_BASE - R_PORT0_BASE));
  return FastPin{&regs->PCNTR3, 1u << (port_pin & 0xFFu)};
}
static inline void pin_set(const FastPin& p, bool high) { *p.pcntr3 = high ? p.bit : (p.bit << 16); }
static inline void end_pulses() { for (uint8_t i = 0; i < 3; ++i) pin_set(step_pin[i], false); }
static inline void write_dirs(uint8_t d) { for (uint8_t i = 0; i < 3; ++i) pin_set(dir_pin[i], d & (1u << i)); }
static inline void start_pulses(uint8_t m) {
  for (uint8_t i = 0; i < 3; ++i) if (m & (1u << i)) pin_set(step_pin[i], true);
}
static inline void setup_pins() {
  for (uint8_t i = 0; i < 3; ++i) {
    step_pin[i] = fast_pin(kStepPins[i]);
    dir_pin[i] = fast_pin(kDirPins[i]);
  }
}
#else
#error "ballplate_fw: add the pin writes and a step timer for this board (AVR and Renesas UNO R4 are supported)"
#endif

static uint8_t last_dirs = 0xff;

// One tick of the step interrupt: end the pulses of the previous tick (50 us wide), set the
// directions when they change, then step.
static inline void step_tick() {
  end_pulses();
  const uint8_t dirs = fw.motion.gen.dir_mask;
  if (dirs != last_dirs) {
    last_dirs = dirs;
    write_dirs(dirs);
  }
  start_pulses(fw.motion.gen.tick());
}

#if defined(__AVR__)
// Step timer: Timer1 in CTC mode, prescaler 8, 16 MHz / 8 / 100 = 20 kHz.
static void start_step_timer() {
  BP_PROFILE_PINS_SETUP();
  noInterrupts();
  TCCR1A = 0;
  TCCR1B = _BV(WGM12) | _BV(CS11);
  TCNT1 = 0;
  OCR1A = (F_CPU / 8 / bp::TICK_HZ) - 1;
  TIMSK1 = _BV(OCIE1A);
  interrupts();
}

ISR(TIMER1_COMPA_vect) {
  BP_PROFILE_BEGIN;
  step_tick();
  // Timer counts since the compare match, x8 cycles: the ISR's latency and cost so far.
  const uint16_t cycles = static_cast<uint16_t>(TCNT1 * 8u);
  if (cycles > isr_cycles_max) isr_cycles_max = cycles;
  BP_PROFILE_END;
}

#elif defined(ARDUINO_ARCH_RENESAS)
// Step timer: a free general-purpose timer (GPT, else AGT) from the core's FspTimer, periodic at
// TICK_HZ; the core calls step_isr from the timer's overflow interrupt. The ISR's cost is timed
// with the Cortex-M4 cycle counter (DWT CYCCNT, 48 MHz: 2400 cycles per 50 us tick) and reported
// as isr_cycles_max; 0xFFFF there means the step timer could not be started (no free timer).
#include <FspTimer.h>
static FspTimer step_timer;

static void step_isr(timer_callback_args_t*) {
  const uint32_t c0 = DWT->CYCCNT;
  step_tick();
  const uint32_t c = DWT->CYCCNT - c0;
  const uint16_t cycles = static_cast<uint16_t>(c > 0xFFFEu ? 0xFFFEu : c);
  if (cycles > isr_cycles_max) isr_cycles_max = cycles;
}

static bool try_start_timer(bool force) {
  uint8_t type = 0;
  const int8_t channel = FspTimer::get_available_timer(type, force);
  if (channel < 0) return false;
  return step_timer.begin(TIMER_MODE_PERIODIC, type, static_cast<uint8_t>(channel),
                          static_cast<float>(bp::TICK_HZ), 0.0f, step_isr) &&
         step_timer.setup_overflow_irq() && step_timer.open() && step_timer.start();
}

static void start_step_timer() {
  setup_pins();
  CoreDebug->DEMCR |= CoreDebug_DEMCR_TRCENA_Msk;  // the cycle counter
  DWT->CYCCNT = 0;
  DWT->CTRL |= DWT_CTRL_CYCCNTENA_Msk;
  // A timer not reserved for PWM first; else one of those (we use no PWM pins).
  if (!try_start_timer(false) && !try_start_timer(true)) isr_cycles_max = 0xFFFF;
}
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
  // Never write more than the port has room for: on the UNO R4 `Serial` is the USB CDC port, whose
  // write() waits for the host to read when its buffer is full (and drops everything while no host
  // has the port open), so writing blind would stall the loop behind a slow host.
  const int room = Serial.availableForWrite();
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
