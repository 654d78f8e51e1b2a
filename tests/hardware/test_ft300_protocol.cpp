// FT 300 wire formats: CRC, frame layout, scaling, and the stream parser's resynchronisation.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "sonospine/robot/ft300_protocol.hpp"

namespace ft = sonospine::robot::ft300;
using Bytes = std::vector<std::uint8_t>;

TEST(Ft300Protocol, CrcIsModbus) {
  const std::string check = "123456789";  // the catalogued check value of CRC-16/MODBUS is 0x4B37
  EXPECT_EQ(ft::crc16Modbus(reinterpret_cast<const std::uint8_t*>(check.data()), check.size()), 0x4B37);
  EXPECT_EQ(ft::crc16Modbus(nullptr, 0), 0xFFFF);
}

TEST(Ft300Protocol, StreamFrameLayout) {
  const ft::Counts c{1, -1, 1000, 0x1234, -32768, 32767};
  const auto f = ft::encodeStreamFrame(c);
  const Bytes expect_head{0x20, 0x4E, 0x01, 0x00, 0xFF, 0xFF, 0xE8, 0x03, 0x34, 0x12, 0x00, 0x80, 0xFF, 0x7F};
  EXPECT_EQ(Bytes(f.begin(), f.begin() + 14), expect_head);  // low byte first
  const std::uint16_t crc = ft::crc16Modbus(f.data(), 14);
  EXPECT_EQ(f[14], crc & 0xFF);  // CRC low byte first
  EXPECT_EQ(f[15], crc >> 8);
}

TEST(Ft300Protocol, ScalingRoundsAndSaturates) {
  ft::Wrench w;
  w << 1.234, -0.005, 400.0, 0.0125, -40.0, 0.0004;
  const ft::Counts c = ft::wrenchToCounts(w);
  EXPECT_EQ(c[0], 123);
  EXPECT_EQ(c[1], -1);  // -0.5 count rounds away from zero
  EXPECT_EQ(c[2], 32767);
  EXPECT_EQ(c[3], 13);
  EXPECT_EQ(c[4], -32768);
  EXPECT_EQ(c[5], 0);
  const ft::Wrench back = ft::countsToWrench(ft::Counts{1050, -200, 32767, 1, -1000, 12});
  EXPECT_DOUBLE_EQ(back[0], 10.50);
  EXPECT_DOUBLE_EQ(back[1], -2.00);
  EXPECT_DOUBLE_EQ(back[2], 327.67);
  EXPECT_DOUBLE_EQ(back[3], 0.001);
  EXPECT_DOUBLE_EQ(back[4], -1.0);
  EXPECT_DOUBLE_EQ(back[5], 0.012);
}

namespace {

Bytes frame(std::int16_t fz) {
  const auto f = ft::encodeStreamFrame(ft::Counts{10, 20, fz, 4, 5, 6});
  return Bytes(f.begin(), f.end());
}

std::vector<int> feedAll(ft::StreamParser& p, const Bytes& bytes, std::size_t chunk) {
  std::vector<int> fz;
  for (std::size_t i = 0; i < bytes.size(); i += chunk) {
    const std::size_t n = std::min(chunk, bytes.size() - i);
    p.feed(std::span<const std::uint8_t>(bytes.data() + i, n), [&](const ft::Counts& c) { fz.push_back(c[2]); });
  }
  return fz;
}

}  // namespace

TEST(Ft300Protocol, ParserFindsFramesAcrossAnyChunking) {
  Bytes stream;
  for (int k = 0; k < 5; ++k) {
    const Bytes f = frame(static_cast<std::int16_t>(100 + k));
    stream.insert(stream.end(), f.begin(), f.end());
  }
  for (const std::size_t chunk : {std::size_t{1}, std::size_t{3}, std::size_t{16}, std::size_t{17}, std::size_t{80}}) {
    ft::StreamParser p;
    EXPECT_EQ(feedAll(p, stream, chunk), (std::vector<int>{100, 101, 102, 103, 104})) << "chunk " << chunk;
    EXPECT_EQ(p.stats().frames, 5u);
    EXPECT_EQ(p.stats().crc_errors, 0u);
    EXPECT_EQ(p.stats().discarded_bytes, 0u);
    EXPECT_EQ(p.buffered(), 0u);
  }
}

TEST(Ft300Protocol, ParserResynchronisesAfterGarbage) {
  // Garbage before, between and inside (a false header followed by junk that runs into a real frame).
  const Bytes g1{0x00, 0xFF, 0x13};
  const Bytes g2{0x20, 0x4E, 0x01, 0x02, 0x03};  // false header: its 16 bytes fail the CRC
  const Bytes g3{0x20};
  Bytes stream = g1;
  for (const auto& part : {frame(1), g2, frame(2), g3, frame(3), frame(4)}) stream.insert(stream.end(), part.begin(), part.end());
  for (const std::size_t chunk : {std::size_t{1}, std::size_t{7}, std::size_t{200}}) {
    ft::StreamParser p;
    EXPECT_EQ(feedAll(p, stream, chunk), (std::vector<int>{1, 2, 3, 4})) << "chunk " << chunk;
    EXPECT_EQ(p.stats().frames, 4u);
    EXPECT_EQ(p.stats().crc_errors, 1u);  // the false header
    EXPECT_EQ(p.stats().discarded_bytes, g1.size() + g2.size() + g3.size());
  }
}

TEST(Ft300Protocol, ParserDropsAndCountsFramesWithABadCrc) {
  Bytes bad = frame(7);
  bad[14] ^= 0x01;
  Bytes stream = frame(6);
  stream.insert(stream.end(), bad.begin(), bad.end());
  const Bytes ok = frame(8);
  stream.insert(stream.end(), ok.begin(), ok.end());
  ft::StreamParser p;
  EXPECT_EQ(feedAll(p, stream, 5), (std::vector<int>{6, 8}));
  EXPECT_EQ(p.stats().crc_errors, 1u);
  EXPECT_EQ(p.stats().discarded_bytes, 16u);
  // A trailing 0x20 may be half a header: kept until the next byte decides.
  p.feed(Bytes{0x20}, [](const ft::Counts&) {});
  EXPECT_EQ(p.buffered(), 1u);
}

TEST(Ft300Protocol, InfoStringsAsRobotiqsDriverPrintsThem) {
  const std::uint16_t fw[3] = {0x4654, 0x5303, 0x0001};
  EXPECT_EQ(ft::decodeFirmware(std::span<const std::uint16_t, 3>(fw)), "FTS-3.0.1");
  const std::uint16_t sn[4] = {0x4142, 0x4300, 0x04D2, 0x0000};
  EXPECT_EQ(ft::decodeSerial(std::span<const std::uint16_t, 4>(sn)), "ABC-1234");
  const std::uint16_t sn_big[4] = {0x4142, 0x4300, 0x0000, 0x0001};
  EXPECT_EQ(ft::decodeSerial(std::span<const std::uint16_t, 4>(sn_big)), "ABC-65536");
  const std::uint16_t none[4] = {0x4142, 0x4300, 0, 0};
  EXPECT_EQ(ft::decodeSerial(std::span<const std::uint16_t, 4>(none)), "UNKNOWN");
}
