// Pixy2 client over SPI: a non-blocking state machine for getBlocks, one small step per
// main-loop pass, so the motion never waits for the camera.
//
// Packet protocol (Pixy2 "serial protocol", the same on SPI, I2C and UART):
//   request:  ae c1 | type | length | payload            (sync 0xc1ae, no checksum)
//   response: af c1 | type | length | sum16 lo hi | payload  (sum16 = sum of payload bytes)
// getBlocks: type 32, payload {sigmap, max_blocks}; answer type 33 with 14-byte blocks
// {sig u16, x u16, y u16, w u16, h u16, angle i16, index u8, age u8}; when no new frame
// is ready the answer is type 3 (error) holding -2 (busy).
#pragma once
#include <stdint.h>

#include "protocol_gen.h"

namespace bp {

class SpiPort {
 public:
  virtual uint8_t transfer(uint8_t out) = 0;  // full duplex, one byte
};

class Pixy2Client {
 public:
  static constexpr uint8_t kTypeGetBlocks = 32;
  static constexpr uint8_t kTypeBlocks = 33;
  static constexpr uint8_t kTypeResult = 1;
  static constexpr uint8_t kTypeError = 3;
  static constexpr uint32_t kPollUs = 4000;     // ask again this long after an answer
  static constexpr uint32_t kTimeoutUs = 20000;  // give up on an answer after this

  explicit Pixy2Client(SpiPort* spi) : spi_(spi) {}
  // One step; returns true when `out` holds a new set of blocks (frame counter, t_us set).
  bool step(uint32_t now_us, proto::Blocks& out);
  bool ok() const { return ok_; }
  uint16_t frames = 0, checksum_errors = 0, timeouts = 0, busy = 0;

 private:
  enum Phase : uint8_t { IDLE, SYNC, HEADER, PAYLOAD };
  SpiPort* spi_;
  Phase phase_ = IDLE;
  uint32_t t_request_ = 0, t_done_ = 0;
  uint8_t prev_ = 0;
  uint8_t header_[4];
  uint8_t n_header_ = 0;
  uint8_t payload_[proto::BLOCKS_MAX_ITEMS * proto::BLOCKS_ITEM_SIZE];
  uint8_t n_payload_ = 0;
  bool ok_ = false;
  bool finish(uint32_t now_us, proto::Blocks& out);
};

}  // namespace bp
