// A noisy serial line for the decoder fuzz: valid host frames go in, and on the way every
// byte, delimiters included, is independently replaced by a random byte (probability
// p_corrupt), dropped (p_drop) or sent twice (p_dup). So corruption hits several bytes of a
// frame and runs across frames: a lost delimiter merges two frames, a new 0x00 splits one.
// The receiver may accept only frames that were sent; anything else it acts on is a false
// accept. Shared by the unit test (short) and the benchmark (fuzz_bench.cpp, 100 M frames).
#pragma once
#include <stdint.h>
#include <string.h>

#include <random>
#include <vector>

#include "framer.h"
#include "protocol_gen.h"

namespace noisy {

const uint8_t kHostMsgs[] = {bp::proto::MSG_IDENTIFY,  bp::proto::MSG_PING,     bp::proto::MSG_SET_LIMITS,
                             bp::proto::MSG_SET_HOME,  bp::proto::MSG_ZERO,     bp::proto::MSG_ENABLE,
                             bp::proto::MSG_RESUME,    bp::proto::MSG_SET_TARGETS, bp::proto::MSG_ESTOP,
                             bp::proto::MSG_CLEAR,     bp::proto::MSG_SET_TELEMETRY, bp::proto::MSG_HOME};

struct Body {
  uint8_t n = 0;
  uint8_t b[bp::proto::MAX_FRAME];
  bool operator==(const Body& o) const { return n == o.n && memcmp(b, o.b, n) == 0; }
};

struct Result {
  uint64_t frames = 0, corrupted = 0, delivered = 0, false_accepts = 0, rejected = 0;
};

// Runs `frames` frames through the line. Decoder: feed(byte) -> true with a candidate body in
// `got` (seq, msg, payload) that passed its check; `acceptable(got)` says whether the firmware
// would act on it (known id, right length). Builder: build(body, wire) -> wire length.
template <class Builder, class Decoder, class Acceptable>
Result run(uint64_t frames, double p_corrupt, double p_drop, double p_dup, uint32_t seed, Builder build,
           Decoder& dec, Acceptable acceptable, double set_targets_share = 0.6) {
  std::mt19937_64 rng(seed);
  // probabilities as 32-bit thresholds: one 64-bit draw gives two decisions
  const uint32_t t_corrupt = static_cast<uint32_t>(p_corrupt * 4294967296.0);
  const uint32_t t_drop = static_cast<uint32_t>(p_drop * 4294967296.0);
  const uint32_t t_dup = static_cast<uint32_t>(p_dup * 4294967296.0);
  const uint32_t t_targets = static_cast<uint32_t>(set_targets_share * 4294967296.0);
  Body recent[8];
  uint32_t head = 0;
  Result r;
  uint8_t wire[bp::proto::MAX_FRAME + 8];
  Body got;
  for (uint64_t k = 0; k < frames; ++k) {
    Body& body = recent[head++ & 7];
    uint64_t x = rng();
    const uint8_t msg = static_cast<uint32_t>(x) < t_targets ? bp::proto::MSG_SET_TARGETS
                                                            : kHostMsgs[(x >> 32) % sizeof(kHostMsgs)];
    const int16_t len = bp::proto::host_payload_size(msg);
    body.n = static_cast<uint8_t>(2 + len);
    body.b[0] = static_cast<uint8_t>(k);
    body.b[1] = msg;
    for (int16_t i = 0; i < len; i += 8) {
      const uint64_t y = rng();
      for (int16_t j = 0; j < 8 && i + j < len; ++j) body.b[2 + i + j] = static_cast<uint8_t>(y >> (8 * j));
    }
    const uint16_t n = build(body, wire);
    bool changed = false;
    for (uint16_t i = 0; i < n; ++i) {
      const uint64_t y = rng();
      const uint32_t a = static_cast<uint32_t>(y), b = static_cast<uint32_t>(y >> 32);
      uint8_t byte = wire[i];
      int copies = 1;
      if (a < t_corrupt) {
        const uint8_t z = static_cast<uint8_t>(b);
        changed |= z != byte;
        byte = z;
      } else if (a < t_corrupt + t_drop) {
        copies = 0;
        changed = true;
      } else if (a < t_corrupt + t_drop + t_dup) {
        copies = 2;
        changed = true;
      }
      for (int c = 0; c < copies; ++c) {
        if (!dec.feed(byte, got)) continue;
        bool sent = false;
        for (int m = 0; m < 8 && !sent; ++m) sent = recent[m] == got;
        if (sent) {
          ++r.delivered;
        } else if (acceptable(got)) {
          ++r.false_accepts;
        } else {
          ++r.rejected;
        }
      }
    }
    r.corrupted += changed;
    ++r.frames;
  }
  return r;
}

// The firmware's own receiver (COBS + CRC-32) as a Decoder.
struct FirmwareDecoder {
  bp::FrameReceiver rx;
  bool feed(uint8_t byte, Body& out) {
    if (!rx.feed(byte)) return false;
    const bp::RxFrame& f = rx.frame();
    out.n = static_cast<uint8_t>(2 + f.len);
    out.b[0] = f.seq;
    out.b[1] = f.msg;
    memcpy(out.b + 2, f.payload, f.len);
    return true;
  }
};

inline uint16_t firmware_build(const Body& body, uint8_t* wire) {
  return bp::build_frame(body.b[0], body.b[1], body.b + 2, static_cast<uint8_t>(body.n - 2), wire);
}

// A frame the firmware would act on: known host message, right payload length.
inline bool acceptable(const Body& b) { return bp::proto::host_payload_size(b.b[1]) == b.n - 2; }

}  // namespace noisy
