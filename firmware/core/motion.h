// Motion: per-axis trapezoidal velocity profiles toward the latest target, retargetable at
// any time, and step generation from a fixed-rate tick.
//
// Split in two so nothing blocks: the planner (main loop, PLAN_PERIOD_US) moves each
// axis's speed toward the fastest speed from which it can still stop at the target
// (v = sqrt(2 a d), capped at the speed limit), changing speed by at most a*dt. The step
// generator (timer interrupt, TICK_HZ) is a phase accumulator per axis: a 32-bit add and
// a carry test, so its cost does not depend on the speed.
#pragma once
#include <stdint.h>

#include "platform.h"
#include "protocol_gen.h"

namespace bp {

constexpr uint32_t TICK_HZ = 20000;        // step interrupt rate (50 us)
constexpr uint32_t PLAN_PERIOD_US = 1000;  // planner update period

struct Limits {
  int32_t min_steps[proto::NUM_AXES];
  int32_t max_steps[proto::NUM_AXES];
  float max_speed;  // steps/s
  float max_accel;  // steps/s^2
  float safe_speed;  // steps/s, HOLD
  bool valid;
};

// Step generation, shared with the interrupt. tick() is the whole ISR body.
struct StepGen {
  volatile int32_t pos[proto::NUM_AXES] = {0, 0, 0};
  volatile uint32_t inc[proto::NUM_AXES] = {0, 0, 0};  // steps per tick * 2^32
  volatile uint8_t dir_mask = 0;  // bit set: axis moves toward +steps
  uint32_t phase[proto::NUM_AXES] = {0, 0, 0};

  // One tick: returns the mask of axes that step now (direction already in dir_mask).
  // Unrolled with constant indices so an 8-bit AVR addresses every variable directly.
  inline uint8_t tick() {
    const uint8_t dirs = dir_mask;
    return static_cast<uint8_t>(axis_tick<0>(dirs) | axis_tick<1>(dirs) | axis_tick<2>(dirs));
  }

  template <uint8_t I>
  inline uint8_t axis_tick(uint8_t dirs) {
    const uint32_t before = phase[I];
    const uint32_t after = before + inc[I];
    phase[I] = after;
    if (after >= before) return 0;  // no carry: no step this tick
    if (dirs & (1u << I)) {
      pos[I] = pos[I] + 1;
    } else {
      pos[I] = pos[I] - 1;
    }
    return static_cast<uint8_t>(1u << I);
  }

  int32_t position(uint8_t axis) const {
    BP_CRITICAL_BEGIN;
    int32_t p = pos[axis];
    BP_CRITICAL_END;
    return p;
  }
};

class Motion {
 public:
  StepGen gen;

  // One planner update of dt seconds with the given speed limit (max or safe speed).
  void plan(float dt, const Limits& lim, float speed_limit);
  // Stop at once (ESTOP, disable): speed 0, target = position.
  void halt();
  // Declare the current position (ZERO).
  void set_position(const int32_t steps[proto::NUM_AXES]);

  void set_target(uint8_t axis, int32_t t) { target_[axis] = t; }
  int32_t target(uint8_t axis) const { return target_[axis]; }
  float speed(uint8_t axis) const { return v_[axis]; }
  bool moving() const;
  bool at_target() const;

 private:
  int32_t target_[proto::NUM_AXES] = {0, 0, 0};
  float v_[proto::NUM_AXES] = {0, 0, 0};  // signed steps/s
  void apply(uint8_t axis);
};

}  // namespace bp
