// C API of the host-built firmware (libbpcore.so), for Python's ctypes: the virtual rig
// and the link tests run the firmware's own code through it.
#include <stdint.h>

#include "host_rig.h"

using bp::HostRig;

extern "C" {

HostRig* bp_rig_new() { return new HostRig(); }
void bp_rig_free(HostRig* r) { delete r; }
void bp_rig_rx(HostRig* r, const uint8_t* data, uint32_t n) { r->rx(data, n); }
uint32_t bp_rig_tx(HostRig* r, uint8_t* out, uint32_t max) { return r->tx(out, max); }
void bp_rig_advance(HostRig* r, uint32_t dt_us) { r->advance(dt_us); }
uint32_t bp_rig_time_us(HostRig* r) { return r->t_us; }
uint8_t bp_rig_state(HostRig* r) { return r->fw.state(); }
uint8_t bp_rig_reason(HostRig* r) { return r->fw.reason(); }
uint8_t bp_rig_drivers(HostRig* r) { return r->drivers ? 1 : 0; }
uint32_t bp_rig_tx_drops(HostRig* r) { return r->fw.tx.drops; }
uint32_t bp_rig_refused(HostRig* r) { return r->fw.refused(); }
uint32_t bp_rig_capped(HostRig* r) { return r->fw.capped(); }
uint32_t bp_envelope_hash() { return bp::envelope::HASH; }
// The firmware's own envelope test, for checking the host's mirror of it.
int bp_envelope_accepts(const int32_t* home, const int32_t* steps, uint16_t max_tilt_cdeg) {
  return bp::Firmware::envelope_accepts(home, steps, max_tilt_cdeg) ? 1 : 0;
}
int bp_envelope_home_ok(const int32_t* home) { return bp::Firmware::home_acceptable(home) ? 1 : 0; }
uint32_t bp_rig_table_hash() { return bp::proto::TABLE_HASH; }
uint32_t bp_rig_protocol_version() { return bp::proto::PROTOCOL_VERSION; }

void bp_rig_positions(HostRig* r, int32_t* out) {
  for (uint8_t i = 0; i < bp::proto::NUM_AXES; ++i) out[i] = r->fw.motion.gen.position(i);
}

void bp_rig_targets(HostRig* r, int32_t* out) {
  for (uint8_t i = 0; i < bp::proto::NUM_AXES; ++i) out[i] = r->fw.motion.target(i);
}

// blocks: n records of 8 int32 {signature, x, y, width, height, angle, index, age}
void bp_rig_pixy_frame(HostRig* r, const int32_t* blocks, uint32_t n) {
  bp::PixyBlock b[bp::Pixy2Emulator::kMaxBlocks];
  if (n > bp::Pixy2Emulator::kMaxBlocks) n = bp::Pixy2Emulator::kMaxBlocks;
  for (uint32_t i = 0; i < n; ++i) {
    const int32_t* v = blocks + 8 * i;
    b[i] = bp::PixyBlock{static_cast<uint16_t>(v[0]), static_cast<uint16_t>(v[1]),
                         static_cast<uint16_t>(v[2]), static_cast<uint16_t>(v[3]),
                         static_cast<uint16_t>(v[4]), static_cast<int16_t>(v[5]),
                         static_cast<uint8_t>(v[6]), static_cast<uint8_t>(v[7])};
  }
  r->pixy.set_frame(b, static_cast<uint8_t>(n));
}

void bp_rig_pixy_corrupt_next(HostRig* r) { r->pixy.corrupt_next(); }
void bp_rig_pixy_raw(HostRig* r, const uint8_t* data, uint32_t n) {
  r->pixy.set_raw_response(data, static_cast<uint16_t>(n > 65535 ? 65535 : n));
}
uint32_t bp_rig_pixy_checksum_errors(HostRig* r) { return r->fw.pixy().checksum_errors; }

int bp_rig_next_event(HostRig* r, uint32_t* t_us, uint8_t* state, uint8_t* reason) {
  bp::RigEvent e;
  if (!r->next_event(e)) return 0;
  *t_us = e.t_us;
  *state = e.state;
  *reason = e.reason;
  return 1;
}

}  // extern "C"
