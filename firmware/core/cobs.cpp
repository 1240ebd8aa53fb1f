#include "cobs.h"

namespace bp {

uint16_t cobs_encode(const uint8_t* in, uint16_t len, uint8_t* out) {
  uint16_t code_pos = 0, o = 1;
  uint8_t code = 1;
  for (uint16_t i = 0; i < len; ++i) {
    if (in[i] == 0) {
      out[code_pos] = code;
      code_pos = o++;
      code = 1;
    } else {
      out[o++] = in[i];
      if (++code == 0xFF) {
        out[code_pos] = code;
        code_pos = o++;
        code = 1;
      }
    }
  }
  out[code_pos] = code;
  return o;
}

int16_t cobs_decode(const uint8_t* in, uint16_t len, uint8_t* out) {
  uint16_t i = 0, o = 0;
  while (i < len) {
    uint8_t code = in[i];
    if (code == 0 || static_cast<uint16_t>(i + code) > len) return -1;
    ++i;
    for (uint8_t k = 1; k < code; ++k) {
      uint8_t b = in[i++];
      if (b == 0) return -1;
      out[o++] = b;
    }
    if (code != 0xFF && i < len) out[o++] = 0;
  }
  return static_cast<int16_t>(o);
}

}  // namespace bp
