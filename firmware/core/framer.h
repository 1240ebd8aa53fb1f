// Frame level of the protocol: byte-at-a-time receiver that resynchronises at every 0x00,
// and a frame writer. Bad frames are counted, never acted on.
#pragma once
#include <stdint.h>

#include "protocol_gen.h"

namespace bp {

constexpr uint8_t kCrcBytes = 4;  // CRC-32, little-endian, after seq, msg and the payload

struct RxFrame {
  uint8_t seq;
  uint8_t msg;
  uint8_t len;  // payload length
  const uint8_t* payload;
};

class FrameReceiver {
 public:
  // Feed one byte; returns true when a valid frame is complete (then read frame()).
  bool feed(uint8_t byte);
  const RxFrame& frame() const { return frame_; }
  uint16_t frames = 0, crc_errors = 0, frame_errors = 0;

 private:
  static constexpr uint16_t kRawMax = proto::MAX_FRAME + 2;  // COBS adds 1 for frames < 254
  uint8_t raw_[kRawMax];
  uint8_t body_[kRawMax];
  uint16_t n_ = 0;
  bool overflow_ = false;
  RxFrame frame_{};
};

// Build a complete wire frame (COBS + delimiter) into out (at least MAX_FRAME + 3 bytes).
// Returns its length, or 0 if the payload is too long.
uint16_t build_frame(uint8_t seq, uint8_t msg, const uint8_t* payload, uint8_t len, uint8_t* out);

}  // namespace bp
