// The firmware's logic, independent of the board: command handling, the grbl-like state
// machine, limits, the watchdog, telemetry and Pixy2 forwarding. The board layer
// (the sketch, or the host harness) feeds received bytes, calls poll() from its main
// loop and motion.gen.tick() from its step timer, and drains tx bytes to the UART.
#pragma once
#include <stdint.h>

#include "envelope_gen.h"
#include "framer.h"
#include "motion.h"
#include "pixy2.h"
#include "protocol_gen.h"

namespace bp {

// What the core asks of the board besides stepping.
class Board {
 public:
  virtual void set_drivers_enabled(bool on) = 0;
};

class TxRing {
 public:
  static constexpr uint16_t kSize = 256;
  bool push(const uint8_t* data, uint16_t n);  // whole frame or nothing
  uint16_t pop(uint8_t* out, uint16_t max);
  uint16_t used() const { return static_cast<uint16_t>(head_ - tail_); }
  uint16_t drops = 0;

 private:
  uint8_t buf_[kSize];
  uint16_t head_ = 0, tail_ = 0;  // free-running; kSize is a power of two
};

class Firmware {
 public:
  Firmware(Board* board, SpiPort* spi) : board_(board), pixy_(spi) {}

  void begin(uint32_t now_us);
  void on_rx_byte(uint8_t b, uint32_t now_us);
  void poll(uint32_t now_us);
  // Board-measured figures reported in STATUS.
  void note_loop_us(uint32_t us) { if (us > loop_us_max_) loop_us_max_ = static_cast<uint16_t>(us > 65535 ? 65535 : us); }
  void note_isr_cycles(uint16_t c) { if (c > isr_cycles_max_) isr_cycles_max_ = c; }

  Motion motion;
  TxRing tx;
  FrameReceiver rx;

  proto::State state() const { return state_; }
  uint8_t reason() const { return reason_; }
  const Limits& limits() const { return limits_; }
  const Pixy2Client& pixy() const { return pixy_; }
  uint32_t clamps() const { return clamps_; }
  uint32_t refused() const { return refused_; }
  uint32_t capped() const { return capped_; }
  // The compiled-in envelope: would these targets be accepted with this home and tilt limit?
  static bool envelope_accepts(const int32_t home[proto::NUM_AXES], const int32_t steps[proto::NUM_AXES],
                               uint16_t max_tilt_cdeg);
  static bool in_box(const int32_t steps[proto::NUM_AXES]);
  static bool home_acceptable(const int32_t home[proto::NUM_AXES]);

 private:
  Board* board_;
  Pixy2Client pixy_;
  Limits limits_{{0, 0, 0}, {0, 0, 0}, 0, 0, 0, false};
  int32_t home_[proto::NUM_AXES] = {0, 0, 0};
  bool home_set_ = false;
  proto::State state_ = proto::STATE_BOOT;
  uint8_t reason_ = proto::CODE_BOOTED;
  uint8_t tx_seq_ = 0;
  // duplicate detection: the last command and the code it was answered with
  bool have_last_ = false;
  uint8_t last_seq_ = 0, last_msg_ = 0, last_code_ = 0;
  uint32_t last_cmd_us_ = 0, last_plan_us_ = 0, last_status_us_ = 0;
  uint8_t status_period_ms_ = proto::DEFAULT_STATUS_PERIOD_MS;
  bool pixy_enable_ = false;
  bool last_clamped_ = false;
  bool last_refused_ = false;
  uint16_t clamps_ = 0, refused_ = 0, capped_ = 0;
  uint16_t max_tilt_cdeg_ = 0;  // the host's tilt limit (SET_LIMITS); the envelope adds its margin
  int32_t target_step_ = 0;     // largest change of a target per SET_TARGETS (from the speed limit)
  uint16_t loop_us_max_ = 0, isr_cycles_max_ = 0;
  uint32_t now_us_ = 0;
  proto::Blocks blocks_{};

  void handle(const RxFrame& f);
  uint8_t execute(const RxFrame& f);
  void enter(proto::State s, uint8_t reason);
  void send(uint8_t msg, const uint8_t* payload, uint8_t len);
  void send_ack(uint8_t req_seq, uint8_t req_msg, uint8_t code);
  void send_status();
  void clamp_targets(const int32_t in[proto::NUM_AXES]);
  uint8_t accept_targets(const int32_t in[proto::NUM_AXES]);
  bool within(const int32_t steps[proto::NUM_AXES]) const;
  void plan(uint32_t now_us);
};

}  // namespace bp
