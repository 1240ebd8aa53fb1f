// A host-side session with a HostRig for the unit tests: builds command frames with the
// generated codec, feeds them to the firmware, decodes everything it answers.
#pragma once
#include <stdint.h>
#include <string.h>

#include <vector>

#include "framer.h"
#include "host_rig.h"

struct Reply {
  uint8_t seq, msg;
  std::vector<uint8_t> payload;
};

struct Session {
  bp::HostRig rig;
  bp::FrameReceiver rx;
  std::vector<Reply> replies;
  uint8_t seq = 0;

  void pump() {
    uint8_t buf[512];
    uint32_t n;
    while ((n = rig.tx(buf, sizeof(buf))) > 0) {
      for (uint32_t i = 0; i < n; ++i) {
        if (rx.feed(buf[i])) {
          const bp::RxFrame& f = rx.frame();
          replies.push_back(Reply{f.seq, f.msg, std::vector<uint8_t>(f.payload, f.payload + f.len)});
        }
      }
    }
  }
  void send_raw(uint8_t s, uint8_t msg, const uint8_t* p, uint8_t len) {
    uint8_t wire[200];
    uint16_t n = bp::build_frame(s, msg, p, len, wire);
    rig.rx(wire, n);
  }
  // Send a command; return the ACK code (or 255 if no ACK came).
  template <class M>
  uint8_t cmd(uint8_t msg, const M& m) {
    uint8_t buf[128];
    uint8_t len = bp::proto::encode(m, buf);
    return cmd_raw(msg, buf, len);
  }
  uint8_t cmd_empty(uint8_t msg) { return cmd_raw(msg, nullptr, 0); }
  uint8_t cmd_raw(uint8_t msg, const uint8_t* p, uint8_t len) {
    const uint8_t s = seq++;
    send_raw(s, msg, p, len);
    return last_ack(s);
  }
  uint8_t last_ack(uint8_t s) {
    pump();
    for (size_t i = replies.size(); i-- > 0;) {
      if (replies[i].msg == bp::proto::MSG_ACK) {
        bp::proto::Ack a;
        bp::proto::decode(replies[i].payload.data(), static_cast<uint8_t>(replies[i].payload.size()), a);
        if (a.req_seq == s) return a.code;
      }
    }
    return 255;
  }
  template <class M>
  bool last(uint8_t msg, M& out) {
    pump();
    for (size_t i = replies.size(); i-- > 0;) {
      if (replies[i].msg == msg)
        return bp::proto::decode(replies[i].payload.data(), static_cast<uint8_t>(replies[i].payload.size()), out);
    }
    return false;
  }
  size_t count(uint8_t msg) {
    pump();
    size_t n = 0;
    for (auto& r : replies) n += r.msg == msg;
    return n;
  }
  // The standard bring-up of the compiled-in rig: its motor travel as limits, the nominal
  // level pose as home and zero, the given tilt limit; then enable.
  void bring_up(uint16_t vmax = 6000, uint32_t amax = 30000, uint16_t safe = 1000,
                uint16_t max_tilt_cdeg = 1000) {
    namespace env = bp::envelope;
    bp::proto::SetLimits l{{env::BOX_LOW[0], env::BOX_LOW[1], env::BOX_LOW[2]},
                           {env::BOX_HIGH[0], env::BOX_HIGH[1], env::BOX_HIGH[2]}, vmax, amax, safe, max_tilt_cdeg};
    cmd(bp::proto::MSG_SET_LIMITS, l);
    bp::proto::SetHome h{{env::NOMINAL_HOME[0], env::NOMINAL_HOME[1], env::NOMINAL_HOME[2]}};
    cmd(bp::proto::MSG_SET_HOME, h);
    bp::proto::Zero z{{env::NOMINAL_HOME[0], env::NOMINAL_HOME[1], env::NOMINAL_HOME[2]}};
    cmd(bp::proto::MSG_ZERO, z);
    bp::proto::Enable e{1};
    cmd(bp::proto::MSG_ENABLE, e);
  }
  // The targets of a pose near home by the compiled-in (linear) map: height change (mm),
  // roll and pitch (deg), rounded to whole steps.
  static void pose(float dh_mm, float roll_deg, float pitch_deg, int32_t out[3],
                   const int32_t* home = bp::envelope::NOMINAL_HOME) {
    const float q[3] = {dh_mm, roll_deg, pitch_deg};
    for (int i = 0; i < 3; ++i) {
      float s = 0;
      for (int j = 0; j < 3; ++j) s += bp::envelope::FORWARD[i][j] * q[j];
      out[i] = home[i] + static_cast<int32_t>(s < 0 ? s - 0.5f : s + 0.5f);
    }
  }
  uint8_t targets(int32_t a, int32_t b, int32_t c) {
    bp::proto::SetTargets t{{a, b, c}};
    return cmd(bp::proto::MSG_SET_TARGETS, t);
  }
  uint8_t tilt(float roll_deg, float pitch_deg) {
    int32_t t[3];
    pose(0, roll_deg, pitch_deg, t);
    return targets(t[0], t[1], t[2]);
  }
  // Advance in 1 ms steps, re-sending nothing (the host is silent).
  void run_ms(uint32_t ms) {
    for (uint32_t i = 0; i < ms; ++i) {
      rig.advance(1000);
      pump();  // the board drains the UART continuously
    }
  }
};
