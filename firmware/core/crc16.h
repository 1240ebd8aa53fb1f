// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, MSB first, no final xor; check 0x29B1),
// bitwise (no 512-byte table); on AVR avr-libc's xmodem update, which is this CRC's step.
#pragma once
#include <stdint.h>
#if defined(__AVR__)
#include <util/crc16.h>  // _crc_xmodem_update: the same polynomial, MSB first, in hand-tuned asm
#endif

namespace bp {

inline uint16_t crc16_update(uint16_t crc, uint8_t byte) {
#if defined(__AVR__)
  return _crc_xmodem_update(crc, byte);
#else
  crc = static_cast<uint16_t>(crc ^ (static_cast<uint16_t>(byte) << 8));
  for (uint8_t i = 0; i < 8; ++i) {
    crc = (crc & 0x8000) ? static_cast<uint16_t>((crc << 1) ^ 0x1021) : static_cast<uint16_t>(crc << 1);
  }
  return crc;
#endif
}

inline uint16_t crc16(const uint8_t* data, uint16_t len, uint16_t crc = 0xFFFF) {
  for (uint16_t i = 0; i < len; ++i) crc = crc16_update(crc, data[i]);
  return crc;
}

}  // namespace bp
