// A Pixy2 on the SPI bus, for host builds: answers getBlocks requests with the packet
// protocol exactly as the camera does (checksummed 0xc1af answers, "busy" when no new
// frame is ready), so the firmware's Pixy2 client runs unchanged against it.
#pragma once
#include <stdint.h>

#include "pixy2.h"

namespace bp {

struct PixyBlock {
  uint16_t signature, x, y, width, height;
  int16_t angle;
  uint8_t index, age;
};

class Pixy2Emulator : public SpiPort {
 public:
  static constexpr uint8_t kMaxBlocks = 16;
  uint8_t transfer(uint8_t out) override;
  // A new camera frame: its blocks are returned by the next getBlocks.
  void set_frame(const PixyBlock* blocks, uint8_t n);
  void corrupt_next() { corrupt_next_ = true; }
  // Answer the next getBlocks with exactly these bytes (a packet built elsewhere).
  void set_raw_response(const uint8_t* data, uint16_t n);
  uint32_t requests = 0, answered_frames = 0;

 private:
  PixyBlock frame_[kMaxBlocks];
  uint8_t n_frame_ = 0;
  bool fresh_ = false, corrupt_next_ = false, raw_next_ = false;
  uint8_t req_[8];
  uint8_t n_req_ = 0;
  uint8_t resp_[6 + kMaxBlocks * 14];
  uint16_t n_resp_ = 0, i_resp_ = 0;
  void on_request();
};

}  // namespace bp
