#include "pixy2_emulator.h"

namespace bp {

void Pixy2Emulator::set_frame(const PixyBlock* blocks, uint8_t n) {
  if (n > kMaxBlocks) n = kMaxBlocks;
  for (uint8_t i = 0; i < n; ++i) frame_[i] = blocks[i];
  n_frame_ = n;
  fresh_ = true;
}

void Pixy2Emulator::set_raw_response(const uint8_t* data, uint16_t n) {
  if (n > sizeof(resp_)) n = sizeof(resp_);
  for (uint16_t i = 0; i < n; ++i) resp_[i] = data[i];
  n_resp_ = n;
  i_resp_ = n;  // held back until the next request
  raw_next_ = true;
}

uint8_t Pixy2Emulator::transfer(uint8_t out) {
  uint8_t in = 0;
  if (i_resp_ < n_resp_) in = resp_[i_resp_++];
  // Collect a request: ae c1 type len payload[len]
  if (n_req_ == 0 && out != 0xae) return in;
  if (n_req_ == 1 && out != 0xc1) {
    n_req_ = 0;
    return in;
  }
  if (n_req_ < sizeof(req_)) req_[n_req_++] = out;
  if (n_req_ >= 4 && n_req_ == 4 + req_[3]) {
    on_request();
    n_req_ = 0;
  } else if (n_req_ >= sizeof(req_)) {
    n_req_ = 0;
  }
  return in;
}

void Pixy2Emulator::on_request() {
  ++requests;
  if (raw_next_) {
    raw_next_ = false;
    i_resp_ = 0;
    return;
  }
  n_resp_ = i_resp_ = 0;
  if (req_[2] != Pixy2Client::kTypeGetBlocks || req_[3] != 2) return;
  const uint8_t sigmap = req_[4], max_blocks = req_[5];
  uint8_t* p = resp_;
  *p++ = 0xaf;
  *p++ = 0xc1;
  if (!fresh_) {
    const uint8_t busy[4] = {0xfe, 0xff, 0xff, 0xff};  // int32 -2
    *p++ = Pixy2Client::kTypeError;
    *p++ = 4;
    uint16_t sum = 0;
    for (uint8_t b : busy) sum = static_cast<uint16_t>(sum + b);
    *p++ = static_cast<uint8_t>(sum);
    *p++ = static_cast<uint8_t>(sum >> 8);
    for (uint8_t b : busy) *p++ = b;
  } else {
    fresh_ = false;
    ++answered_frames;
    uint8_t* type = p++;
    uint8_t* len = p++;
    uint8_t* sum_at = p;
    p += 2;
    uint8_t* payload = p;
    uint8_t n = 0;
    for (uint8_t i = 0; i < n_frame_ && n < max_blocks; ++i) {
      const PixyBlock& b = frame_[i];
      if (b.signature < 8 && !(sigmap & (1u << (b.signature - 1)))) continue;
      const uint16_t v[6] = {b.signature, b.x, b.y, b.width, b.height, static_cast<uint16_t>(b.angle)};
      for (uint16_t w : v) {
        *p++ = static_cast<uint8_t>(w);
        *p++ = static_cast<uint8_t>(w >> 8);
      }
      *p++ = b.index;
      *p++ = b.age;
      ++n;
    }
    *type = Pixy2Client::kTypeBlocks;
    *len = static_cast<uint8_t>(p - payload);
    uint16_t sum = 0;
    for (uint8_t* q = payload; q < p; ++q) sum = static_cast<uint16_t>(sum + *q);
    if (corrupt_next_) {
      sum = static_cast<uint16_t>(sum ^ 0x0100);
      corrupt_next_ = false;
    }
    sum_at[0] = static_cast<uint8_t>(sum);
    sum_at[1] = static_cast<uint8_t>(sum >> 8);
  }
  n_resp_ = static_cast<uint16_t>(p - resp_);
}

}  // namespace bp
