// Little-endian field access for the protocol codec (byte by byte: no alignment or
// endianness assumptions, so it is the same on AVR, ARM and the host).
#pragma once
#include <stdint.h>

namespace bp {
namespace proto {

inline uint8_t* put_u8(uint8_t* p, uint8_t v) { *p++ = v; return p; }
inline uint8_t* put_i8(uint8_t* p, int8_t v) { *p++ = static_cast<uint8_t>(v); return p; }
inline uint8_t* put_u16(uint8_t* p, uint16_t v) {
  *p++ = static_cast<uint8_t>(v);
  *p++ = static_cast<uint8_t>(v >> 8);
  return p;
}
inline uint8_t* put_i16(uint8_t* p, int16_t v) { return put_u16(p, static_cast<uint16_t>(v)); }
inline uint8_t* put_u32(uint8_t* p, uint32_t v) {
  for (uint8_t i = 0; i < 4; ++i) *p++ = static_cast<uint8_t>(v >> (8 * i));
  return p;
}
inline uint8_t* put_i32(uint8_t* p, int32_t v) { return put_u32(p, static_cast<uint32_t>(v)); }

inline const uint8_t* get_u8(const uint8_t* p, uint8_t& v) { v = *p++; return p; }
inline const uint8_t* get_i8(const uint8_t* p, int8_t& v) { v = static_cast<int8_t>(*p++); return p; }
inline const uint8_t* get_u16(const uint8_t* p, uint16_t& v) {
  v = static_cast<uint16_t>(p[0] | (static_cast<uint16_t>(p[1]) << 8));
  return p + 2;
}
inline const uint8_t* get_i16(const uint8_t* p, int16_t& v) {
  uint16_t u;
  p = get_u16(p, u);
  v = static_cast<int16_t>(u);
  return p;
}
inline const uint8_t* get_u32(const uint8_t* p, uint32_t& v) {
  v = 0;
  for (uint8_t i = 0; i < 4; ++i) v |= static_cast<uint32_t>(p[i]) << (8 * i);
  return p + 4;
}
inline const uint8_t* get_i32(const uint8_t* p, int32_t& v) {
  uint32_t u;
  p = get_u32(p, u);
  v = static_cast<int32_t>(u);
  return p;
}

}  // namespace proto
}  // namespace bp
