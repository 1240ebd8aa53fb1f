// The one place the core knows what it runs on: how to read data shared with the
// step interrupt without tearing (32-bit values on an 8-bit AVR), and which board id
// to report in IDENTIFY_REPLY.
#pragma once
#include <stdint.h>

#if defined(__AVR__)
#include <avr/interrupt.h>
#include <avr/io.h>
#define BP_CRITICAL_BEGIN uint8_t bp_sreg_ = SREG; cli()
#define BP_CRITICAL_END SREG = bp_sreg_
#define BP_BOARD 1
#elif defined(ARDUINO)
#include <Arduino.h>
#define BP_CRITICAL_BEGIN noInterrupts()
#define BP_CRITICAL_END interrupts()
#if defined(ARDUINO_ARCH_RENESAS)
#define BP_BOARD 2
#else
#define BP_BOARD 3
#endif
#else
// Host build: single-threaded, the "interrupt" is called from the same thread.
#define BP_CRITICAL_BEGIN do {} while (0)
#define BP_CRITICAL_END do {} while (0)
#define BP_BOARD 0
#endif
