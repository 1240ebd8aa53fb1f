// The firmware core on the host: virtual time, the step "interrupt" at TICK_HZ, the main
// loop every kLoopUs, a Pixy2 emulator on the SPI bus. Used by the unit tests and, through
// the C API (capi.cpp), by the Python virtual rig and link tests.
#pragma once
#include <stdint.h>

#include "firmware.h"
#include "pixy2_emulator.h"

namespace bp {

struct RigEvent {
  uint32_t t_us;
  uint8_t state, reason;
};

class HostRig final : public Board {
 public:
  static constexpr uint32_t kTickUs = 1000000UL / TICK_HZ;
  static constexpr uint32_t kLoopUs = 100;

  HostRig() : fw(this, &pixy) { fw.begin(0); }
  void set_drivers_enabled(bool on) override { drivers = on; }

  void rx(const uint8_t* data, uint32_t n);
  uint32_t tx(uint8_t* out, uint32_t max) { return fw.tx.pop(out, max > 65535 ? 65535 : static_cast<uint16_t>(max)); }
  void advance(uint32_t dt_us);
  bool next_event(RigEvent& e);

  Pixy2Emulator pixy;
  Firmware fw;
  uint32_t t_us = 0;
  bool drivers = false;

 private:
  uint32_t due_us_ = 0;  // the time the callers have asked for so far (t_us is past it by under a tick)
  uint32_t next_loop_us_ = 0;
  RigEvent events_[32];
  uint8_t ev_head_ = 0, ev_tail_ = 0;
  uint8_t last_state_ = 0xff;
  void note_state();
};

}  // namespace bp
