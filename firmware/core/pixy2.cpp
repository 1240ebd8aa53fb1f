#include "pixy2.h"

namespace bp {

namespace {
constexpr uint8_t kChunk = 16;  // bytes moved per step: ~8 us at 2 MHz
}

bool Pixy2Client::step(uint32_t now_us, proto::Blocks& out) {
  switch (phase_) {
    case IDLE: {
      if (now_us - t_done_ < kPollUs) return false;
      const uint8_t req[6] = {0xae, 0xc1, kTypeGetBlocks, 2, 0xff, proto::BLOCKS_MAX_ITEMS};
      for (uint8_t i = 0; i < 6; ++i) spi_->transfer(req[i]);
      t_request_ = now_us;
      prev_ = 0;
      phase_ = SYNC;
      return false;
    }
    case SYNC:
      for (uint8_t i = 0; i < kChunk; ++i) {
        const uint8_t b = spi_->transfer(0);
        if (prev_ == 0xaf && b == 0xc1) {
          phase_ = HEADER;
          n_header_ = 0;
          return false;
        }
        prev_ = b;
      }
      break;
    case HEADER:
      while (n_header_ < 4) header_[n_header_++] = spi_->transfer(0);
      if (header_[1] > sizeof(payload_)) {
        ++checksum_errors;  // a length no answer of ours can have: treat as corrupt
        ok_ = false;
        phase_ = IDLE;
        t_done_ = now_us;
        return false;
      }
      n_payload_ = 0;
      phase_ = PAYLOAD;
      if (header_[1] == 0) return finish(now_us, out);
      return false;
    case PAYLOAD:
      for (uint8_t i = 0; i < kChunk && n_payload_ < header_[1]; ++i) {
        payload_[n_payload_++] = spi_->transfer(0);
      }
      if (n_payload_ == header_[1]) return finish(now_us, out);
      return false;
  }
  if (now_us - t_request_ > kTimeoutUs) {
    ++timeouts;
    ok_ = false;
    phase_ = IDLE;
    t_done_ = now_us;
  }
  return false;
}

bool Pixy2Client::finish(uint32_t now_us, proto::Blocks& out) {
  phase_ = IDLE;
  t_done_ = now_us;
  uint16_t sum = 0;
  for (uint8_t i = 0; i < n_payload_; ++i) sum = static_cast<uint16_t>(sum + payload_[i]);
  const uint16_t expected = static_cast<uint16_t>(header_[2] | (header_[3] << 8));
  if (sum != expected) {
    ++checksum_errors;
    ok_ = false;
    return false;
  }
  ok_ = true;
  const uint8_t type = header_[0];
  if (type != kTypeBlocks) {
    if (type == kTypeResult || type == kTypeError) ++busy;
    return false;
  }
  if (n_payload_ % proto::BLOCKS_ITEM_SIZE != 0) {
    ++checksum_errors;
    ok_ = false;
    return false;
  }
  // The Pixy2 block layout is the BLOCKS item layout: decode the items with the generated codec.
  uint8_t raw[proto::BLOCKS_FIXED_SIZE + sizeof(payload_)];
  for (uint8_t i = 0; i < proto::BLOCKS_FIXED_SIZE; ++i) raw[i] = 0;
  for (uint8_t i = 0; i < n_payload_; ++i) raw[proto::BLOCKS_FIXED_SIZE + i] = payload_[i];
  if (!proto::decode(raw, static_cast<uint8_t>(proto::BLOCKS_FIXED_SIZE + n_payload_), out)) {
    ++checksum_errors;
    return false;
  }
  out.frame = ++frames;
  out.t_us = now_us;
  return true;
}

}  // namespace bp
