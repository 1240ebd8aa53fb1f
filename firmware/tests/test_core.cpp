// Host unit tests of the firmware core: codec, framing, motion, limits, state machine,
// watchdog, duplicates, Pixy2 forwarding.
#include <math.h>
#include <stdlib.h>

#include "check.h"
#include "cobs.h"
#include "crc16.h"
#include "session.h"

using namespace bp;
using namespace bp::proto;

TEST(crc16_is_ccitt_false) {
  const uint8_t s[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  CHECK_EQ(crc16(s, 9), 0x29B1);
}

TEST(cobs_round_trips_random_data) {
  srand(1);
  uint8_t in[300], enc[310], dec[310];
  for (int trial = 0; trial < 2000; ++trial) {
    const uint16_t n = static_cast<uint16_t>(rand() % 300);
    for (uint16_t i = 0; i < n; ++i) in[i] = (rand() % 4 == 0) ? 0 : static_cast<uint8_t>(rand());
    const uint16_t m = cobs_encode(in, n, enc);
    for (uint16_t i = 0; i < m; ++i) CHECK(enc[i] != 0);
    CHECK_EQ(cobs_decode(enc, m, dec), n);
    CHECK(memcmp(in, dec, n) == 0);
  }
}

TEST(identify_reports_version_and_table_hash) {
  Session s;
  s.send_raw(7, MSG_IDENTIFY, nullptr, 0);
  IdentifyReply r;
  CHECK(s.last(MSG_IDENTIFY_REPLY, r));
  CHECK_EQ(r.req_seq, 7);
  CHECK_EQ(r.protocol_version, PROTOCOL_VERSION);
  CHECK_EQ(r.table_hash, TABLE_HASH);
  CHECK_EQ(r.watchdog_ms, 250);
  CHECK_EQ(r.state, STATE_BOOT);
}

TEST(ping_answers_with_token) {
  Session s;
  Ping p{0xdeadbeef};
  s.cmd(MSG_PING, p);
  Pong r;
  CHECK(s.last(MSG_PONG, r));
  CHECK_EQ(r.token, 0xdeadbeef);
}

TEST(state_machine_refuses_out_of_order_commands) {
  Session s;
  Enable on{1};
  CHECK_EQ(s.cmd(MSG_ENABLE, on), CODE_NOT_ZEROED);
  SetTargets t{{10, 10, 10}};
  CHECK_EQ(s.cmd(MSG_SET_TARGETS, t), CODE_NOT_ZEROED);
  Zero z{{0, 0, 0}};
  CHECK_EQ(s.cmd(MSG_ZERO, z), CODE_OK);
  CHECK_EQ(s.rig.fw.state(), STATE_IDLE);
  CHECK_EQ(s.cmd(MSG_ENABLE, on), CODE_LIMITS_INVALID);  // no limits yet
  SetLimits l{{-100, -100, -100}, {100, 100, 100}, 6000, 30000, 1000};
  CHECK_EQ(s.cmd(MSG_SET_LIMITS, l), CODE_OK);
  CHECK_EQ(s.cmd(MSG_ENABLE, on), CODE_HOME_OUTSIDE);  // no home yet
  SetHome far{{500, 0, 0}};
  CHECK_EQ(s.cmd(MSG_SET_HOME, far), CODE_HOME_OUTSIDE);
  SetHome h{{0, 0, 0}};
  CHECK_EQ(s.cmd(MSG_SET_HOME, h), CODE_OK);
  CHECK_EQ(s.cmd(MSG_SET_TARGETS, t), CODE_BAD_STATE);  // IDLE
  CHECK_EQ(s.cmd(MSG_ENABLE, on), CODE_OK);
  CHECK_EQ(s.rig.fw.state(), STATE_RUNNING);
  CHECK(s.rig.drivers);
  CHECK_EQ(s.cmd(MSG_ZERO, z), CODE_BAD_STATE);
  CHECK_EQ(s.cmd(MSG_SET_TARGETS, t), CODE_OK);
  Enable off{0};
  CHECK_EQ(s.cmd(MSG_ENABLE, off), CODE_OK);
  CHECK_EQ(s.rig.fw.state(), STATE_IDLE);
  CHECK(!s.rig.drivers);
}

TEST(limits_are_checked_against_hard_caps) {
  Session s;
  SetLimits l{{0, 0, 0}, {10, 10, 10}, 9000, 30000, 1000};
  CHECK_EQ(s.cmd(MSG_SET_LIMITS, l), CODE_LIMITS_INVALID);
  l.max_speed_steps_s = 6000;
  l.max_accel_steps_s2 = 300000;
  CHECK_EQ(s.cmd(MSG_SET_LIMITS, l), CODE_LIMITS_INVALID);
  l.max_accel_steps_s2 = 30000;
  l.min_steps[1] = 20;
  CHECK_EQ(s.cmd(MSG_SET_LIMITS, l), CODE_LIMITS_INVALID);
  l.min_steps[1] = 0;
  l.safe_speed_steps_s = 7000;
  CHECK_EQ(s.cmd(MSG_SET_LIMITS, l), CODE_LIMITS_INVALID);
  l.safe_speed_steps_s = 0;
  CHECK_EQ(s.cmd(MSG_SET_LIMITS, l), CODE_LIMITS_INVALID);
  CHECK(!s.rig.fw.limits().valid);
}

TEST(limits_that_exclude_the_position_are_refused_while_running) {
  Session s;
  s.bring_up();
  s.targets(1000, 1000, 1000);
  s.run_ms(200);
  SetLimits l{{-100, -100, -100}, {100, 100, 100}, 6000, 30000, 1000};
  CHECK_EQ(s.cmd(MSG_SET_LIMITS, l), CODE_LIMITS_INVALID);
  CHECK_EQ(s.rig.fw.state(), STATE_RUNNING);
  SetLimits wide{{-4000, -4000, -4000}, {4000, 4000, 4000}, 3000, 30000, 1000};
  CHECK_EQ(s.cmd(MSG_SET_LIMITS, wide), CODE_OK);
}

TEST(unknown_and_short_messages_are_refused) {
  Session s;
  CHECK_EQ(s.cmd_raw(0x42, nullptr, 0), CODE_UNKNOWN_MESSAGE);
  const uint8_t two[2] = {1, 2};
  CHECK_EQ(s.cmd_raw(MSG_SET_TARGETS, two, 2), CODE_BAD_LENGTH);
}

// Run to the target, recording per-ms speed and acceleration.
static void run_profile(Session& s, int32_t target, uint32_t ms, double& vmax_seen,
                        double& amax_seen, int32_t& overshoot) {
  double prev_v = 0;
  int32_t prev = s.rig.fw.motion.gen.position(0);
  vmax_seen = amax_seen = 0;
  overshoot = 0;
  for (uint32_t i = 0; i < ms; ++i) {
    s.run_ms(1);
    const int32_t p = s.rig.fw.motion.gen.position(0);
    const double v = (p - prev) * 1000.0;
    if (i > 0 && fabs(v - prev_v) > amax_seen) amax_seen = fabs(v - prev_v);
    if (fabs(v) > vmax_seen) vmax_seen = fabs(v);
    const int32_t past = target > 0 ? p - target : target - p;
    if (past > overshoot) overshoot = past;
    prev_v = v;
    prev = p;
    if (i % 100 == 0) {
      s.targets(target, target, target);  // keep the watchdog fed
    }
  }
}

TEST(trapezoid_reaches_target_within_speed_and_accel) {
  Session s;
  s.bring_up();
  s.targets(4000, 4000, 4000);
  double vmax, dvmax;
  int32_t over;
  run_profile(s, 4000, 1500, vmax, dvmax, over);
  for (uint8_t i = 0; i < 3; ++i) CHECK_EQ(s.rig.fw.motion.gen.position(i), 4000);
  CHECK(!s.rig.fw.motion.moving());
  // per-ms step counts quantise speed to 1000 steps/s; the profile itself never exceeds it
  CHECK(vmax <= 6000 + 1000);
  CHECK(vmax >= 5000);
  CHECK(dvmax <= 30.0 * 1 + 2000);  // a(30 steps/s per ms) + one-step quantisation of two samples
  CHECK(over <= 1);
  // 4000 steps at 6000 steps/s, 30000 steps/s^2: 0.2 s ramps + 0.467 s cruise = 0.867 s
  Status st;
  CHECK(s.last(MSG_STATUS, st));
  CHECK(st.flags & FLAG_AT_TARGET);
}

TEST(time_to_target_matches_the_trapezoid) {
  Session s;
  s.bring_up();
  s.targets(4000, 4000, 4000);
  uint32_t t_reach = 0;
  for (uint32_t ms = 1; ms < 2000 && !t_reach; ++ms) {
    s.rig.advance(1000);
    if (ms % 100 == 0) s.targets(4000, 4000, 4000);
    if (s.rig.fw.motion.gen.position(0) == 4000) t_reach = ms;
  }
  CHECK(t_reach >= 860 && t_reach <= 900);
}

// The planner's own speeds: never above the limit, changing by at most a*dt per update
// (the final stop at the target from below sqrt(2a) excepted).
TEST(planner_speed_and_accel_bounds_are_exact) {
  Session s;
  s.bring_up();
  s.targets(3000, -1500, 200);
  float prev[3] = {0, 0, 0};
  float vmax = 0, dvmax = 0;
  for (int ms = 0; ms < 1500; ++ms) {
    if (ms == 300) s.targets(-3000, 2500, -200);  // retarget mid-move
    if (ms % 100 == 0 && ms != 300) s.targets(ms < 300 ? 3000 : -3000, ms < 300 ? -1500 : 2500, ms < 300 ? 200 : -200);
    s.run_ms(1);
    for (uint8_t i = 0; i < 3; ++i) {
      const float v = s.rig.fw.motion.speed(i);
      if (fabsf(v) > vmax) vmax = fabsf(v);
      const bool final_stop = v == 0.0f && fabsf(prev[i]) <= sqrtf(2.0f * 30000.0f);
      if (!final_stop && fabsf(v - prev[i]) > dvmax) dvmax = fabsf(v - prev[i]);
      prev[i] = v;
    }
  }
  printf("  planner: max speed %.1f steps/s, max dv per update %.2f steps/s\n", vmax, dvmax);
  CHECK(vmax <= 6000.0f);
  CHECK(vmax >= 5999.0f);
  CHECK(dvmax <= 30.0f * 1.1f + 0.01f);  // a*dt, dt = 1.0..1.1 ms (the loop runs every 100 us)
}

TEST(retarget_mid_move_reverses_smoothly) {
  Session s;
  s.bring_up();
  s.targets(4000, 4000, 4000);
  s.run_ms(200);
  const int32_t mid = s.rig.fw.motion.gen.position(0);
  CHECK(mid > 500);
  s.targets(-2000, -2000, -2000);
  double vmax, dvmax;
  int32_t over;
  run_profile(s, -2000, 2500, vmax, dvmax, over);
  CHECK_EQ(s.rig.fw.motion.gen.position(0), -2000);
  CHECK(dvmax <= 2030);
  CHECK(over <= 1);
}

TEST(targets_are_clamped_to_travel) {
  Session s;
  s.bring_up();
  SetTargets t{{9000, -9000, 100}};
  CHECK_EQ(s.cmd(MSG_SET_TARGETS, t), CODE_CLAMPED);
  CHECK_EQ(s.rig.fw.motion.target(0), 5000);
  CHECK_EQ(s.rig.fw.motion.target(1), -5000);
  CHECK_EQ(s.rig.fw.motion.target(2), 100);
  CHECK_EQ(s.rig.fw.clamps(), 1);
}

TEST(watchdog_holds_after_250ms_and_levels_at_safe_speed) {
  Session s;
  s.bring_up(100, 6000, 30000, 1000);
  s.targets(3000, 3000, 3000);
  s.run_ms(249);
  CHECK_EQ(s.rig.fw.state(), STATE_RUNNING);
  s.run_ms(2);
  CHECK_EQ(s.rig.fw.state(), STATE_HOLD);
  CHECK_EQ(s.rig.fw.reason(), CODE_WATCHDOG);
  Event e;
  CHECK(s.last(MSG_EVENT, e));
  CHECK_EQ(e.state, STATE_HOLD);
  CHECK_EQ(e.reason, CODE_WATCHDOG);
  // after braking, the speed never exceeds the safe speed
  s.run_ms(300);
  int32_t prev = s.rig.fw.motion.gen.position(0);
  double vmax = 0;
  for (int i = 0; i < 4000; ++i) {
    s.run_ms(1);
    const int32_t p = s.rig.fw.motion.gen.position(0);
    if (fabs((p - prev) * 1000.0) > vmax) vmax = fabs((p - prev) * 1000.0);
    prev = p;
  }
  CHECK(vmax <= 1000 + 1000);
  for (uint8_t i = 0; i < 3; ++i) CHECK_EQ(s.rig.fw.motion.gen.position(i), 100);
  CHECK_EQ(s.rig.fw.state(), STATE_HOLD);  // stays in HOLD, even with targets coming again
  SetTargets t{{0, 0, 0}};
  CHECK_EQ(s.cmd(MSG_SET_TARGETS, t), CODE_IN_HOLD);
  Enable on{1};
  CHECK_EQ(s.cmd(MSG_ENABLE, on), CODE_IN_HOLD);
  CHECK_EQ(s.cmd_empty(MSG_RESUME), CODE_OK);
  CHECK_EQ(s.rig.fw.state(), STATE_RUNNING);
  CHECK_EQ(s.cmd(MSG_SET_TARGETS, t), CODE_OK);
}

TEST(bad_frames_do_not_feed_the_watchdog) {
  Session s;
  s.bring_up();
  for (int i = 0; i < 300; ++i) {
    s.rig.advance(1000);
    const uint8_t junk[] = {0x05, 0x11, 0x22, 0x33, 0x44, 0x00};
    s.rig.rx(junk, sizeof(junk));
  }
  CHECK_EQ(s.rig.fw.state(), STATE_HOLD);
  CHECK(s.rig.fw.rx.crc_errors + s.rig.fw.rx.frame_errors >= 300);
}

TEST(estop_stops_at_once_and_latches) {
  Session s;
  s.bring_up();
  s.targets(4000, 4000, 4000);
  for (int i = 0; i < 200; ++i) s.rig.advance(1000);
  CHECK_EQ(s.cmd_empty(MSG_ESTOP), CODE_OK);
  const int32_t p = s.rig.fw.motion.gen.position(0);
  for (int i = 0; i < 100; ++i) s.rig.advance(1000);
  CHECK_EQ(s.rig.fw.motion.gen.position(0), p);
  CHECK(!s.rig.drivers);
  Enable on{1};
  CHECK_EQ(s.cmd(MSG_ENABLE, on), CODE_IN_ESTOP);
  CHECK_EQ(s.cmd_empty(MSG_CLEAR), CODE_OK);
  CHECK_EQ(s.rig.fw.state(), STATE_BOOT);
}

TEST(retransmitted_command_is_answered_not_repeated) {
  Session s;
  s.bring_up();
  s.targets(1000, 1000, 1000);
  for (int i = 0; i < 100; ++i) s.rig.advance(1000);
  // HOME with seq 50, then the "same" frame again (the host lost the ACK)
  s.send_raw(50, MSG_HOME, nullptr, 0);
  CHECK_EQ(s.last_ack(50), CODE_OK);
  s.targets(2000, 2000, 2000);  // a new command in between is a new seq
  const size_t acks = s.count(MSG_ACK);
  s.send_raw(s.seq - 1, MSG_SET_TARGETS, nullptr, 0);  // duplicate seq+msg, even wrong length
  CHECK_EQ(s.count(MSG_ACK), acks + 1);
  CHECK_EQ(s.rig.fw.motion.target(0), 2000);
}

TEST(status_telemetry_at_the_requested_period) {
  Session s;
  const size_t before = s.count(MSG_STATUS);
  s.run_ms(1000);
  const size_t n = s.count(MSG_STATUS) - before;
  CHECK(n >= 60 && n <= 64);  // 16 ms -> 62.5 Hz
  SetTelemetry t{10, 0};
  s.cmd(MSG_SET_TELEMETRY, t);
  const size_t b2 = s.count(MSG_STATUS);
  s.run_ms(1000);
  CHECK(s.count(MSG_STATUS) - b2 >= 99);
}

TEST(pixy_blocks_are_forwarded) {
  Session s;
  SetTelemetry t{16, 1};
  s.cmd(MSG_SET_TELEMETRY, t);
  PixyBlock b[2] = {{1, 158, 104, 20, 21, 0, 3, 9}, {2, 10, 20, 5, 6, -45, 4, 1}};
  s.rig.pixy.set_frame(b, 2);
  s.run_ms(10);
  Blocks got;
  CHECK(s.last(MSG_BLOCKS, got));
  CHECK_EQ(got.n_items, 2);
  CHECK_EQ(got.items[0].x, 158);
  CHECK_EQ(got.items[0].y, 104);
  CHECK_EQ(got.items[0].width, 20);
  CHECK_EQ(got.items[0].age, 9);
  CHECK_EQ(got.items[1].angle, -45);
  CHECK_EQ(got.items[1].signature, 2);
  CHECK_EQ(got.frame, 1);
  // no new frame: busy answers are not forwarded
  const size_t n = s.count(MSG_BLOCKS);
  s.run_ms(50);
  CHECK_EQ(s.count(MSG_BLOCKS), n);
  CHECK(s.rig.fw.pixy().busy > 3);
  // a corrupted checksum is dropped, the next frame goes through
  s.rig.pixy.corrupt_next();
  s.rig.pixy.set_frame(b, 1);
  s.run_ms(10);
  CHECK_EQ(s.count(MSG_BLOCKS), n);
  CHECK_EQ(s.rig.fw.pixy().checksum_errors, 1);
  s.rig.pixy.set_frame(b, 1);
  s.run_ms(10);
  CHECK_EQ(s.count(MSG_BLOCKS), n + 1);
  CHECK(s.last(MSG_BLOCKS, got));
  CHECK_EQ(got.n_items, 1);
}

TEST(empty_frame_forwards_zero_blocks) {
  Session s;
  SetTelemetry t{16, 1};
  s.cmd(MSG_SET_TELEMETRY, t);
  s.rig.pixy.set_frame(nullptr, 0);
  s.run_ms(10);
  Blocks got;
  CHECK(s.last(MSG_BLOCKS, got));
  CHECK_EQ(got.n_items, 0);
}

TEST(planner_overrun_is_a_fault) {
  Session s;
  s.bring_up();
  s.targets(100, 100, 100);
  // call poll directly with a 60 ms gap, as a stalled main loop would
  s.rig.fw.poll(s.rig.t_us + 60000);
  CHECK_EQ(s.rig.fw.state(), STATE_FAULT);
  CHECK_EQ(s.rig.fw.reason(), CODE_FAULT_OVERRUN);
}
