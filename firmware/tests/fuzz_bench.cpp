// The frame check under a noisy line, at scale: `fuzz_bench FRAMES P_CORRUPT [SEED]` sends
// FRAMES host frames through noisy_line.h (each byte replaced with probability P_CORRUPT,
// dropped or doubled with P_CORRUPT/10 each) twice: framed as the firmware frames them
// (COBS + CRC-32) into the firmware's own receiver, and framed with the CRC-16/CCITT-FALSE
// of protocol v1 into the same COBS receiver with that check, for comparison. Prints one
// line per check. Built without sanitizers at -O2 (make -C firmware fuzz-bench).
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "cobs.h"
#include "noisy_line.h"

namespace {

uint16_t crc16_ccitt_false(const uint8_t* d, uint16_t n) {
  uint16_t crc = 0xFFFF;
  for (uint16_t i = 0; i < n; ++i) {
    crc = static_cast<uint16_t>(crc ^ (static_cast<uint16_t>(d[i]) << 8));
    for (int b = 0; b < 8; ++b) crc = (crc & 0x8000) ? static_cast<uint16_t>((crc << 1) ^ 0x1021) : static_cast<uint16_t>(crc << 1);
  }
  return crc;
}

uint16_t build16(const noisy::Body& body, uint8_t* wire) {
  uint8_t raw[bp::proto::MAX_FRAME + 2];
  memcpy(raw, body.b, body.n);
  const uint16_t c = crc16_ccitt_false(raw, body.n);
  raw[body.n] = static_cast<uint8_t>(c);
  raw[body.n + 1] = static_cast<uint8_t>(c >> 8);
  uint16_t n = bp::cobs_encode(raw, static_cast<uint16_t>(body.n + 2), wire);
  wire[n++] = 0;
  return n;
}

// The protocol v1 receiver: COBS, at least 4 bytes, CRC-16 over all but the last two.
struct Decoder16 {
  uint8_t raw[bp::proto::MAX_FRAME + 2], body[bp::proto::MAX_FRAME + 2];
  uint16_t n = 0;
  bool overflow = false;
  bool feed(uint8_t byte, noisy::Body& out) {
    if (byte != 0) {
      if (n < sizeof(raw)) raw[n++] = byte; else overflow = true;
      return false;
    }
    const uint16_t len_raw = n;
    const bool over = overflow;
    n = 0;
    overflow = false;
    if (len_raw == 0 || over) return false;
    const int16_t len = bp::cobs_decode(raw, len_raw, body);
    if (len < 4 || len > static_cast<int16_t>(bp::proto::MAX_FRAME)) return false;
    const uint16_t got = static_cast<uint16_t>(body[len - 2] | (body[len - 1] << 8));
    if (crc16_ccitt_false(body, static_cast<uint16_t>(len - 2)) != got) return false;
    out.n = static_cast<uint8_t>(len - 2);
    memcpy(out.b, body, out.n);
    return true;
  }
};

void report(const char* name, const noisy::Result& r, double seconds) {
  printf("%s: %llu frames, %llu damaged (%.1f %%), %llu delivered, %llu false accepts, %.1f s\n", name,
         static_cast<unsigned long long>(r.frames), static_cast<unsigned long long>(r.corrupted),
         100.0 * static_cast<double>(r.corrupted) / static_cast<double>(r.frames),
         static_cast<unsigned long long>(r.delivered), static_cast<unsigned long long>(r.false_accepts), seconds);
  fflush(stdout);
}

double now_s() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    fprintf(stderr, "usage: fuzz_bench FRAMES P_CORRUPT [SEED] [crc32|crc16|both]\n");
    return 2;
  }
  const uint64_t frames = strtoull(argv[1], nullptr, 10);
  const double p = atof(argv[2]);
  const uint32_t seed = argc > 3 ? static_cast<uint32_t>(strtoul(argv[3], nullptr, 10)) : 1;
  const char* which = argc > 4 ? argv[4] : "both";
  if (frames == 0 || !(p >= 0 && p < 0.5)) {
    fprintf(stderr, "fuzz_bench: FRAMES > 0 and 0 <= P_CORRUPT < 0.5\n");
    return 2;
  }
  if (strcmp(which, "crc16") != 0) {
    noisy::FirmwareDecoder dec;
    const double t0 = now_s();
    const noisy::Result r = noisy::run(frames, p, p / 10, p / 10, seed, noisy::firmware_build, dec, noisy::acceptable);
    report("crc32", r, now_s() - t0);
  }
  if (strcmp(which, "crc32") != 0) {
    Decoder16 dec;
    const double t0 = now_s();
    const noisy::Result r = noisy::run(frames, p, p / 10, p / 10, seed, build16, dec, noisy::acceptable);
    report("crc16", r, now_s() - t0);
  }
  return 0;
}
