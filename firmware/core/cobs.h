// Consistent Overhead Byte Stuffing: encoded data has no 0x00, which is the frame delimiter.
#pragma once
#include <stdint.h>

namespace bp {

// Encode len bytes of in into out (room for len + len/254 + 1); returns the encoded length.
uint16_t cobs_encode(const uint8_t* in, uint16_t len, uint8_t* out);

// Decode in place-safe (out may equal in); returns the decoded length, or -1 if invalid.
int16_t cobs_decode(const uint8_t* in, uint16_t len, uint8_t* out);

}  // namespace bp
