// Ft300 (libmodbus + stream reader) against Ft300Emulator on a pseudo-terminal pair.
#include <gtest/gtest.h>

#include <chrono>
#include <functional>
#include <thread>

#include "emulators/ft300_emulator.hpp"
#include "sonospine/robot/ft300.hpp"

using namespace std::chrono_literals;
using sonospine::emulators::Ft300Emulator;
using sonospine::emulators::Ft300EmulatorConfig;
using sonospine::robot::Ft300;
using sonospine::robot::Ft300Config;
using sonospine::robot::Ft300Error;
using sonospine::robot::HwClock;
using sonospine::robot::LinkState;

namespace {

template <typename F>
bool eventually(F&& pred, std::chrono::milliseconds within) {
  const auto end = HwClock::now() + within;
  while (HwClock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(1ms);
  }
  return pred();
}

std::string messageOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(nothing thrown)";
}

class Ft300Test : public ::testing::Test {
 protected:
  // Tests that are not about the watchdog use a wide stale threshold (20 periods) so
  // that a loaded CI machine does not trip it; the watchdog test uses the default 3.
  void start(Ft300EmulatorConfig ec = {}, double stale_periods = 20.0) {
    emu_ = std::make_unique<Ft300Emulator>(ec);
    emu_->start();
    emu_->setWrench({1.5, -2.25, 12.0, 0.125, -0.5, 0.01});
    Ft300Config c;
    c.port = emu_->devicePath();
    c.modbus_timeout = 200ms;
    c.stale_periods = stale_periods;
    sensor_ = std::make_unique<Ft300>(c);
    sensor_->open();
  }
  // Waits until the emulator has sent nothing for a while and the reader has seen it all.
  void quiesce() {
    emu_->pauseStream(true);
    std::this_thread::sleep_for(60ms);
  }
  std::unique_ptr<Ft300Emulator> emu_;
  std::unique_ptr<Ft300> sensor_;
};

}  // namespace

TEST_F(Ft300Test, OpensAndReadsTheInformationRegisters) {
  start();
  EXPECT_EQ(sensor_->info().firmware, "FTS-3.0.1");
  EXPECT_EQ(sensor_->info().serial, "ABC-1234");
  EXPECT_EQ(sensor_->info().production_year, 2019);
  const auto regs = sensor_->readRegisters(180, 6);  // FC03, slave 9, 0x00B4, 6 registers
  EXPECT_EQ(static_cast<std::int16_t>(regs[0]), 150);
  EXPECT_EQ(static_cast<std::int16_t>(regs[1]), -225);
  EXPECT_EQ(static_cast<std::int16_t>(regs[4]), -500);
  const auto w = sensor_->readWrench();
  EXPECT_DOUBLE_EQ(w[2], 12.0);
  EXPECT_DOUBLE_EQ(w[3], 0.125);
  EXPECT_EQ(sensor_->health().state, LinkState::NotStarted);
  EXPECT_FALSE(sensor_->latest());
}

TEST_F(Ft300Test, ModbusExceptionsNameTheProblem) {
  start();
  const std::string msg = messageOf([&] { sensor_->readRegisters(300, 2); });
  EXPECT_NE(msg.find("FC03 read of 2 register(s) at 300"), std::string::npos) << msg;
  EXPECT_NE(msg.find("Illegal data address"), std::string::npos) << msg;
  // A read that runs past the end of a block is refused too, then reads work again.
  EXPECT_THROW(sensor_->readRegisters(513, 3), Ft300Error);
  EXPECT_EQ(sensor_->readRegisters(514, 1)[0], 2019);
  EXPECT_GE(emu_->stats().modbus_exceptions, 2u);
}

TEST_F(Ft300Test, StreamsTheValuesAsSent) {
  start();
  sensor_->startStream();
  EXPECT_TRUE(sensor_->streaming());
  EXPECT_THROW(sensor_->readRegisters(180, 6), Ft300Error);  // the sensor no longer answers Modbus
  const auto s = sensor_->waitForNewer(0, 500ms);
  ASSERT_TRUE(s);
  EXPECT_DOUBLE_EQ(s->wrench[0], 1.5);
  EXPECT_DOUBLE_EQ(s->wrench[1], -2.25);
  EXPECT_DOUBLE_EQ(s->wrench[2], 12.0);
  EXPECT_DOUBLE_EQ(s->wrench[3], 0.125);
  EXPECT_DOUBLE_EQ(s->wrench[4], -0.5);
  EXPECT_DOUBLE_EQ(s->wrench[5], 0.01);
  emu_->setWrench({-300.0, 0.01, 0.0, 30.0, -0.001, 0.0});
  ASSERT_TRUE(eventually([&] { return sensor_->latest()->wrench[0] == -300.0; }, 500ms));
  const auto w = sensor_->latest()->wrench;
  EXPECT_DOUBLE_EQ(w[1], 0.01);
  EXPECT_DOUBLE_EQ(w[3], 30.0);
  EXPECT_DOUBLE_EQ(w[4], -0.001);
  EXPECT_TRUE(sensor_->health().ok()) << sensor_->health().message;
  // 100 Hz: about 20 frames in 0.2 s, with consecutive sequence numbers.
  const auto first = sensor_->latest()->sequence;
  std::this_thread::sleep_for(200ms);
  EXPECT_GE(sensor_->latest()->sequence - first, 15u);
  quiesce();
  const auto c = sensor_->counters();
  EXPECT_EQ(c.frames, emu_->stats().frames_sent);
  EXPECT_EQ(c.crc_errors, 0u);
  EXPECT_EQ(c.discarded_bytes, 0u);
  EXPECT_EQ(sensor_->latest()->sequence, c.frames);
}

TEST_F(Ft300Test, FramesWithACrcErrorAreDroppedAndCounted) {
  start();
  sensor_->startStream();
  ASSERT_TRUE(sensor_->waitForNewer(0, 500ms));
  emu_->corruptNextFrames(3);
  std::this_thread::sleep_for(100ms);
  quiesce();
  const auto c = sensor_->counters();
  EXPECT_EQ(c.crc_errors, 3u);
  EXPECT_EQ(c.frames + 3, emu_->stats().frames_sent);
  EXPECT_EQ(sensor_->latest()->sequence, c.frames);  // only valid frames become samples
}

TEST_F(Ft300Test, GarbageBetweenFramesIsSkipped) {
  start();
  sensor_->startStream();
  ASSERT_TRUE(sensor_->waitForNewer(0, 500ms));
  const std::vector<std::uint8_t> garbage{0x00, 0x20, 0x4E, 0x11, 0x22, 0xFF, 0x20, 0x13};
  for (int k = 0; k < 5; ++k) {
    emu_->injectGarbage(garbage);
    std::this_thread::sleep_for(25ms);
  }
  emu_->setWrench({4.0, 5.0, 6.0, 0.004, 0.005, 0.006});
  std::this_thread::sleep_for(50ms);
  quiesce();
  const auto c = sensor_->counters();
  EXPECT_EQ(c.frames, emu_->stats().frames_sent);  // no valid frame lost
  EXPECT_EQ(c.discarded_bytes, 5 * garbage.size());
  EXPECT_GE(c.crc_errors, 5u);  // each false header
  EXPECT_DOUBLE_EQ(sensor_->latest()->wrench[2], 6.0);
}

TEST_F(Ft300Test, StaleStreamTripsTheWatchdog) {
  start({}, 3.0);
  sensor_->startStream();
  ASSERT_TRUE(sensor_->waitForNewer(0, 500ms));
  ASSERT_TRUE(eventually([&] { return sensor_->health().ok(); }, 200ms));
  emu_->pauseStream(true);
  ASSERT_TRUE(eventually([&] { return sensor_->health().state == LinkState::Stale; }, 1000ms));
  const auto last = sensor_->latest()->stamp;
  const double latency = std::chrono::duration<double>(HwClock::now() - last).count();
  // Live, this measures the test thread's scheduling as much as the reader: a loose bound.
  EXPECT_LT(latency, 0.03 + 0.25) << "stale noticed " << latency << " s after the last frame";
  EXPECT_EQ(sensor_->healthAt(last + 29ms).state, LinkState::Ok);
  EXPECT_EQ(sensor_->healthAt(last + 31ms).state, LinkState::Stale);
  EXPECT_NE(sensor_->health().message.find("no valid frame for"), std::string::npos);
  EXPECT_TRUE(eventually([&] { return sensor_->counters().stale_events >= 1; }, 200ms));
  emu_->pauseStream(false);
  EXPECT_TRUE(eventually([&] { return sensor_->health().ok(); }, 500ms));
}

TEST_F(Ft300Test, StopStreamSendsFfBurstsUntilTheStreamStops) {
  Ft300EmulatorConfig ec;
  ec.stop_after_ff_bytes = 120;  // needs three bursts of 50
  start(ec);
  sensor_->startStream();
  ASSERT_TRUE(sensor_->waitForNewer(0, 500ms));
  sensor_->stopStream();
  EXPECT_FALSE(sensor_->streaming());
  const auto st = emu_->stats();
  EXPECT_FALSE(st.streaming);
  EXPECT_EQ(st.stream_stops, 1u);
  EXPECT_GE(st.ff_bytes, 120u);
  EXPECT_GE(sensor_->counters().stop_bursts, 3u);
  // Modbus works again, and the stream can be restarted.
  EXPECT_EQ(sensor_->readRegisters(514, 1)[0], 2019);
  sensor_->startStream();
  EXPECT_TRUE(sensor_->waitForNewer(0, 500ms));
}

TEST_F(Ft300Test, OpenStopsAStreamLeftRunning) {
  Ft300EmulatorConfig ec;
  ec.stream_at_start = true;
  start(ec);
  EXPECT_EQ(sensor_->info().firmware, "FTS-3.0.1");
  EXPECT_FALSE(emu_->stats().streaming);
  EXPECT_EQ(emu_->stats().stream_stops, 1u);
}

TEST_F(Ft300Test, UnpluggedConverterIsReportedLost) {
  start();
  sensor_->startStream();
  ASSERT_TRUE(sensor_->waitForNewer(0, 500ms));
  emu_->hangUp();
  ASSERT_TRUE(eventually([&] { return sensor_->health().state == LinkState::Lost; }, 500ms));
  EXPECT_NE(sensor_->health().message.find(sensor_->config().port), std::string::npos);
  sensor_->close();  // nothing left to stop: no throw
}

TEST(Ft300Open, MissingPortGivesAClearError) {
  Ft300Config c;
  c.port = "/dev/does-not-exist-ttyUSB9";
  Ft300 sensor(c);
  const std::string msg = messageOf([&] { sensor.open(); });
  EXPECT_EQ(msg, "FT300 /dev/does-not-exist-ttyUSB9: cannot open: No such file or directory");
  EXPECT_FALSE(sensor.isOpen());
}

TEST(Ft300Open, SilentDeviceIsNotTakenForASensor) {
  // A pty with no emulator behind it: the port opens, nobody answers.
  Ft300EmulatorConfig ec;
  ec.slave = 5;  // answers only slave 5: requests for slave 9 get no reply
  Ft300Emulator emu(ec);
  emu.start();
  Ft300Config c;
  c.port = emu.devicePath();
  c.modbus_timeout = 100ms;
  Ft300 sensor(c);
  const std::string msg = messageOf([&] { sensor.open(); });
  EXPECT_NE(msg.find("FC03 read of 3 register(s) at 500"), std::string::npos) << msg;
  EXPECT_NE(msg.find("slave 9"), std::string::npos) << msg;
  EXPECT_FALSE(sensor.isOpen());
  EXPECT_GE(emu.stats().ignored_requests, 1u);
}
