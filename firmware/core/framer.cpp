#include "framer.h"

#include "cobs.h"
#include "crc32.h"

namespace bp {

bool FrameReceiver::feed(uint8_t byte) {
  if (byte != 0) {
    if (n_ < kRawMax) {
      raw_[n_++] = byte;
    } else {
      overflow_ = true;
    }
    return false;
  }
  uint16_t n = n_;
  bool overflow = overflow_;
  n_ = 0;
  overflow_ = false;
  if (n == 0) return false;  // idle delimiters
  if (overflow) {
    ++frame_errors;
    return false;
  }
  int16_t len = cobs_decode(raw_, n, body_);
  if (len < 2 + kCrcBytes || len > static_cast<int16_t>(proto::MAX_FRAME)) {
    ++frame_errors;
    return false;
  }
  const uint8_t* c = body_ + len - kCrcBytes;
  const uint32_t got = static_cast<uint32_t>(c[0]) | (static_cast<uint32_t>(c[1]) << 8) |
                       (static_cast<uint32_t>(c[2]) << 16) | (static_cast<uint32_t>(c[3]) << 24);
  if (crc32(body_, static_cast<uint16_t>(len - kCrcBytes)) != got) {
    ++crc_errors;
    return false;
  }
  ++frames;
  frame_.seq = body_[0];
  frame_.msg = body_[1];
  frame_.len = static_cast<uint8_t>(len - 2 - kCrcBytes);
  frame_.payload = body_ + 2;
  return true;
}

uint16_t build_frame(uint8_t seq, uint8_t msg, const uint8_t* payload, uint8_t len, uint8_t* out) {
  if (static_cast<uint16_t>(len) + 2 + kCrcBytes > proto::MAX_FRAME) return 0;
  uint8_t body[proto::MAX_FRAME];
  body[0] = seq;
  body[1] = msg;
  for (uint8_t i = 0; i < len; ++i) body[2 + i] = payload[i];
  const uint32_t crc = crc32(body, static_cast<uint16_t>(len + 2));
  for (uint8_t i = 0; i < kCrcBytes; ++i) body[len + 2 + i] = static_cast<uint8_t>(crc >> (8 * i));
  uint16_t n = cobs_encode(body, static_cast<uint16_t>(len + 2 + kCrcBytes), out);
  out[n++] = 0;
  return n;
}

}  // namespace bp
