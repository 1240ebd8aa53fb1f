// Fuzz of the firmware's decoder (built with AddressSanitizer and UBSan by `make test`):
// a stream of valid, mutated and random frames. Every valid frame must come through,
// nothing else may be accepted as a command, and the receiver resynchronises at the next
// delimiter. A noisy line corrupts several bytes per frame and across frames (5 % of the
// bytes); a last pass feeds junk into the whole firmware.
#include <stdint.h>
#include <string.h>

#include <random>
#include <set>
#include <vector>

#include "check.h"
#include "framer.h"
#include "host_rig.h"
#include "noisy_line.h"

using namespace bp;
using namespace bp::proto;

namespace {

const uint8_t kHostMsgs[] = {MSG_IDENTIFY, MSG_PING, MSG_SET_LIMITS, MSG_SET_HOME, MSG_ZERO,
                             MSG_ENABLE, MSG_RESUME, MSG_SET_TARGETS, MSG_ESTOP, MSG_CLEAR,
                             MSG_SET_TELEMETRY, MSG_HOME};

struct Gen {
  std::mt19937 rng{12345};
  uint32_t u(uint32_t n) { return static_cast<uint32_t>(rng() % n); }
  std::vector<uint8_t> valid(std::vector<uint8_t>* body_out) {
    const uint8_t msg = kHostMsgs[u(sizeof(kHostMsgs))];
    const uint8_t len = static_cast<uint8_t>(host_payload_size(msg));
    uint8_t payload[64];
    for (uint8_t i = 0; i < len; ++i) payload[i] = static_cast<uint8_t>(u(4) == 0 ? 0 : rng());
    uint8_t wire[MAX_FRAME + 3];
    const uint8_t seq = static_cast<uint8_t>(rng());
    const uint16_t n = build_frame(seq, msg, payload, len, wire);
    if (body_out) {
      body_out->assign({seq, msg});
      body_out->insert(body_out->end(), payload, payload + len);
    }
    return std::vector<uint8_t>(wire, wire + n);
  }
  std::vector<uint8_t> mutate(std::vector<uint8_t> f) {
    f.pop_back();  // work on the frame without its delimiter
    switch (u(4)) {
      case 0: {  // 1..3 bit flips
        const uint32_t k = 1 + u(3);
        for (uint32_t i = 0; i < k; ++i) f[u(static_cast<uint32_t>(f.size()))] ^= static_cast<uint8_t>(1u << u(8));
        break;
      }
      case 1:  // drop a byte
        f.erase(f.begin() + u(static_cast<uint32_t>(f.size())));
        break;
      case 2:  // insert a byte
        f.insert(f.begin() + u(static_cast<uint32_t>(f.size()) + 1), static_cast<uint8_t>(rng()));
        break;
      default:  // truncate
        f.resize(u(static_cast<uint32_t>(f.size())));
        break;
    }
    f.push_back(0);
    return f;
  }
  std::vector<uint8_t> garbage() {
    std::vector<uint8_t> g(u(300));
    for (auto& b : g) b = static_cast<uint8_t>(rng());
    g.push_back(0);
    return g;
  }
};

// A frame the firmware would act on: CRC good, id known, payload length right.
bool acceptable(const RxFrame& f) { return host_payload_size(f.msg) == f.len; }

}  // namespace

TEST(fuzz_decoder_120k_frames) {
  Gen g;
  FrameReceiver rx;
  std::set<std::vector<uint8_t>> sent;
  uint32_t n_valid = 0, n_mut = 0, n_garbage = 0, got_valid = 0, false_accepts = 0;
  uint32_t missed = 0;
  for (uint32_t i = 0; i < 120000; ++i) {
    const uint32_t kind = g.u(10);
    std::vector<uint8_t> body;
    std::vector<uint8_t> bytes;
    if (kind < 4) {
      bytes = g.valid(&body);
      sent.insert(body);
      ++n_valid;
    } else if (kind < 8) {
      std::vector<uint8_t> orig;
      bytes = g.mutate(g.valid(&orig));
      sent.insert(orig);  // a mutation that undoes itself is the original, not a corruption
      ++n_mut;
    } else {
      bytes = g.garbage();
      ++n_garbage;
    }
    bool accepted_this = false;
    for (uint8_t b : bytes) {
      if (rx.feed(b)) {
        const RxFrame& f = rx.frame();
        std::vector<uint8_t> fb{f.seq, f.msg};
        fb.insert(fb.end(), f.payload, f.payload + f.len);
        if (kind < 4 && fb == body) {
          ++got_valid;
          accepted_this = true;
        } else if (acceptable(f) && !sent.count(fb)) {
          ++false_accepts;
        }
      }
    }
    if (kind < 4 && !accepted_this) ++missed;
  }
  printf("  fuzz: %u valid (%u received, %u missed), %u mutated, %u garbage; "
         "crc errors %u, frame errors %u, false accepts %u\n",
         n_valid, got_valid, missed, n_mut, n_garbage, rx.crc_errors, rx.frame_errors, false_accepts);
  CHECK(n_valid + n_mut + n_garbage >= 100000);
  CHECK_EQ(missed, 0);          // resynchronised: every valid frame after junk came through
  CHECK_EQ(false_accepts, 0);   // nothing corrupted accepted as a command
}

// 5 % of the bytes replaced, 0.5 % dropped, 0.5 % doubled: about two thirds of the frames
// damaged, often several bytes and across delimiters. CRC-32 must let none of them through.
// (benchmarks/bench_frame_check.py runs 100 M frames, and CRC-16 for comparison.)
TEST(fuzz_noisy_line_several_bytes_across_frames) {
  noisy::FirmwareDecoder dec;
  const noisy::Result r = noisy::run(400000, 0.05, 0.005, 0.005, 99, noisy::firmware_build, dec, noisy::acceptable);
  printf("  noisy line: %llu frames, %llu damaged, %llu delivered, %llu rejected after the CRC, "
         "crc errors %u, frame errors %u, false accepts %llu\n",
         static_cast<unsigned long long>(r.frames), static_cast<unsigned long long>(r.corrupted),
         static_cast<unsigned long long>(r.delivered), static_cast<unsigned long long>(r.rejected),
         dec.rx.crc_errors, dec.rx.frame_errors, static_cast<unsigned long long>(r.false_accepts));
  CHECK(r.corrupted > r.frames / 2);
  // an undamaged frame is lost only when the damage before it took its delimiter
  CHECK(r.delivered >= (r.frames - r.corrupted) * 9 / 10);
  CHECK_EQ(r.false_accepts, 0);
}

TEST(fuzz_whole_firmware_survives_junk) {
  Gen g;
  g.rng.seed(777);
  HostRig rig;
  uint8_t out[512];
  for (uint32_t i = 0; i < 20000; ++i) {
    std::vector<uint8_t> bytes = g.u(2) ? g.mutate(g.valid(nullptr)) : g.garbage();
    rig.rx(bytes.data(), static_cast<uint32_t>(bytes.size()));
    if (i % 20 == 0) rig.advance(1000);
    while (rig.tx(out, sizeof(out))) {
    }
  }
  // The firmware still answers an identify after all that.
  uint8_t wire[16];
  const uint16_t n = build_frame(1, MSG_IDENTIFY, nullptr, 0, wire);
  rig.rx(wire, n);
  FrameReceiver rx;
  bool identified = false;
  uint32_t k;
  while ((k = rig.tx(out, sizeof(out))) > 0) {
    for (uint32_t i = 0; i < k; ++i) {
      if (rx.feed(out[i]) && rx.frame().msg == MSG_IDENTIFY_REPLY) identified = true;
    }
  }
  CHECK(identified);
}
