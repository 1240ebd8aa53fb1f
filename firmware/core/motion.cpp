#include "motion.h"

#include <math.h>

namespace bp {

namespace {
constexpr float kIncPerStepS = 4294967296.0f / static_cast<float>(TICK_HZ);
}

void Motion::apply(uint8_t axis) {
  const float v = v_[axis];
  const uint32_t inc = static_cast<uint32_t>(fabsf(v) * kIncPerStepS);
  const uint8_t bit = static_cast<uint8_t>(1u << axis);
  BP_CRITICAL_BEGIN;
  if (v > 0) {
    gen.dir_mask = static_cast<uint8_t>(gen.dir_mask | bit);
  } else if (v < 0) {
    gen.dir_mask = static_cast<uint8_t>(gen.dir_mask & ~bit);
  }
  gen.inc[axis] = inc;
  BP_CRITICAL_END;
}

void Motion::plan(float dt, const Limits& lim, float speed_limit) {
  const float a = lim.max_accel;
  const float dv = a * dt;
  // Stopping from this speed within one step is allowed at the target: without it the
  // discrete planner would hunt +/-1 step around the target.
  const float v_stop_one = sqrtf(2.0f * a);
  for (uint8_t i = 0; i < proto::NUM_AXES; ++i) {
    const int32_t p = gen.position(i);
    const int32_t d = target_[i] - p;
    float v = v_[i];
    if (d == 0 && fabsf(v) <= v_stop_one) {
      v = 0.0f;
    } else {
      // Distance left after this update at the current speed, so the profile brakes in time.
      const float dist = fabsf(static_cast<float>(d)) - fabsf(v) * dt * 0.5f;
      float v_des = dist > 0 ? sqrtf(2.0f * a * dist) : 0.0f;
      if (v_des > speed_limit) v_des = speed_limit;
      if (d < 0) v_des = -v_des;
      if (v < v_des) {
        v = (v + dv < v_des) ? v + dv : v_des;
      } else {
        v = (v - dv > v_des) ? v - dv : v_des;
      }
    }
    v_[i] = v;
    apply(i);
  }
}

void Motion::halt() {
  for (uint8_t i = 0; i < proto::NUM_AXES; ++i) {
    v_[i] = 0.0f;
    apply(i);
    target_[i] = gen.position(i);
  }
}

void Motion::set_position(const int32_t steps[proto::NUM_AXES]) {
  for (uint8_t i = 0; i < proto::NUM_AXES; ++i) {
    v_[i] = 0.0f;
    apply(i);
    BP_CRITICAL_BEGIN;
    gen.pos[i] = steps[i];
    gen.phase[i] = 0;
    BP_CRITICAL_END;
    target_[i] = steps[i];
  }
}

bool Motion::moving() const {
  for (uint8_t i = 0; i < proto::NUM_AXES; ++i) {
    if (v_[i] != 0.0f) return true;
  }
  return false;
}

bool Motion::at_target() const {
  for (uint8_t i = 0; i < proto::NUM_AXES; ++i) {
    if (gen.position(i) != target_[i]) return false;
  }
  return true;
}

}  // namespace bp
