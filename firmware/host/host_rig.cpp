#include "host_rig.h"

namespace bp {

void HostRig::note_state() {
  if (fw.state() == last_state_) return;
  last_state_ = fw.state();
  RigEvent e{t_us, fw.state(), fw.reason()};
  const uint8_t next = static_cast<uint8_t>((ev_head_ + 1) % 32);
  if (next != ev_tail_) {
    events_[ev_head_] = e;
    ev_head_ = next;
  }
}

void HostRig::rx(const uint8_t* data, uint32_t n) {
  for (uint32_t i = 0; i < n; ++i) {
    fw.on_rx_byte(data[i], t_us);
    note_state();
  }
}

void HostRig::advance(uint32_t dt_us) {
  // The clock runs in whole ticks: a tick past the time asked for is paid back by the next call, so
  // the board's time is the sum of the times asked for (to within a tick), whatever each call's size.
  due_us_ += dt_us;
  note_state();
  while (static_cast<int32_t>(due_us_ - t_us) > 0) {
    t_us += kTickUs;
    fw.motion.gen.tick();
    if (static_cast<int32_t>(t_us - next_loop_us_) >= 0) {
      next_loop_us_ = t_us + kLoopUs;
      fw.poll(t_us);
      note_state();
    }
  }
}

bool HostRig::next_event(RigEvent& e) {
  if (ev_tail_ == ev_head_) return false;
  e = events_[ev_tail_];
  ev_tail_ = static_cast<uint8_t>((ev_tail_ + 1) % 32);
  return true;
}

}  // namespace bp
