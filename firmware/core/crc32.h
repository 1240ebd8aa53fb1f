// CRC-32 (IEEE 802.3, zlib's): reflected polynomial 0xEDB88320, init 0xFFFFFFFF, final xor
// 0xFFFFFFFF; check value of "123456789" is 0xCBF43926. A nibble table (16 words) keeps it
// small on an AVR and about four times faster than bit by bit.
#pragma once
#include <stdint.h>

namespace bp {

namespace crc32_detail {
// crc32_detail::kNibble[n] is the CRC register update for the 4-bit value n.
constexpr uint32_t kNibble[16] = {
    0x00000000UL, 0x1DB71064UL, 0x3B6E20C8UL, 0x26D930ACUL, 0x76DC4190UL, 0x6B6B51F4UL,
    0x4DB26158UL, 0x5005713CUL, 0xEDB88320UL, 0xF00F9344UL, 0xD6D6A3E8UL, 0xCB61B38CUL,
    0x9B64C2B0UL, 0x86D3D2D4UL, 0xA00AE278UL, 0xBDBDF21CUL};
}  // namespace crc32_detail

// Update a running (pre-inverted) register with one byte.
inline uint32_t crc32_update(uint32_t reg, uint8_t byte) {
  reg ^= byte;
  reg = (reg >> 4) ^ crc32_detail::kNibble[reg & 0x0F];
  reg = (reg >> 4) ^ crc32_detail::kNibble[reg & 0x0F];
  return reg;
}

inline uint32_t crc32(const uint8_t* data, uint16_t len) {
  uint32_t reg = 0xFFFFFFFFUL;
  for (uint16_t i = 0; i < len; ++i) reg = crc32_update(reg, data[i]);
  return reg ^ 0xFFFFFFFFUL;
}

}  // namespace bp
