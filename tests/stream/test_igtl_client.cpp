// IgtlClient against a sender written with OpenIGTLink's own API
// (igtl_test_server.hpp): frames arrive exactly as served, posed by the probe
// transform nearest in time (or the image matrix); malformed, short and
// CRC-broken messages are counted and skipped; a server that goes away is
// reported and never blocks takeFrame().
#include <gtest/gtest.h>
#include <igtl_header.h>
#include <igtl_image.h>
#include <igtl_util.h>

#include <Eigen/Geometry>
#include <chrono>
#include <functional>
#include <thread>

#include "igtl_test_server.hpp"
#include "sonospine/stream/igtl_client.hpp"
#include "sonospine/stream/igtl_server.hpp"

using namespace std::chrono_literals;
using sonospine::stream::IgtlClient;
using sonospine::stream::IgtlClientConfig;
using sonospine::stream::IgtlLinkState;
using sonospine::stream::PoseSource;
using sonospine::stream::ReceivedFrame;

namespace {

bool waitUntil(const std::function<bool()>& done, std::chrono::milliseconds timeout = 3000ms) {
  const auto until = std::chrono::steady_clock::now() + timeout;
  while (!done()) {
    if (std::chrono::steady_clock::now() > until) return false;
    std::this_thread::sleep_for(1ms);
  }
  return true;
}

std::vector<std::uint8_t> pixelsOf(int n, int w, int h) {
  std::vector<std::uint8_t> px(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  for (std::size_t i = 0; i < px.size(); ++i) px[i] = static_cast<std::uint8_t>((i * 13 + static_cast<std::size_t>(n) * 7) % 256);
  return px;
}

Eigen::Matrix3d rotationOf(int n) {
  return Eigen::AngleAxisd(0.3 + 0.05 * n, Eigen::Vector3d(0.2, -0.6, 0.7).normalized()).toRotationMatrix();
}

Eigen::Matrix4d poseOf(int n) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = rotationOf(n);
  T.topRightCorner<3, 1>() = Eigen::Vector3d(410.0 + n, -120.0 + 2.0 * n, 95.5);
  return T;
}

Eigen::Matrix4d imageMatrixOf(int n, int w, int h, double sx, double sy) {
  const Eigen::Matrix4d T = poseOf(n);
  return sonospine::stream::imageToReference(T.topLeftCorner<3, 3>(), T.topRightCorner<3, 1>() * 1e-3, w, h, sx, sy, 0.5 * w);
}

/// What arrives is the float on the wire.
void expectFloatEqual(const Eigen::Matrix4d& got, const Eigen::Matrix4d& sent, double tol = 0.0) {
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) EXPECT_NEAR(got(r, c), static_cast<float>(sent(r, c)), tol) << "element " << r << "," << c;
}

struct Connected {
  igtl_test::TestServer server;
  IgtlClient client;
  explicit Connected(IgtlClientConfig cfg = {}) : client(withPort(cfg, server.port())) {
    client.start();
    if (!server.accept()) throw std::runtime_error("client did not connect");
    if (!client.waitConnected(3.0)) throw std::runtime_error("client not connected");
  }
  static IgtlClientConfig withPort(IgtlClientConfig c, int port) {
    c.port = port;
    return c;
  }
  void sendFrame(int n, double t_s, int w = 64, int h = 48) {
    server.send(igtl_test::imageMessage("Image_Reference", w, h, pixelsOf(n, w, h), 0.2, 0.25, imageMatrixOf(n, w, h, 0.2, 0.25), t_s));
    server.send(igtl_test::transformMessage("ProbeToReference", poseOf(n), t_s));
  }
};

}  // namespace

TEST(IgtlClient, FramesMatchWhatTheServerSent) {
  Connected c;
  EXPECT_EQ(c.client.state(), IgtlLinkState::Connected);
  for (int n = 1; n <= 3; ++n) {
    SCOPED_TRACE(n);
    c.sendFrame(n, 100.0 + 0.1 * n, 640, 480);
    const std::optional<ReceivedFrame> f = c.client.waitFrame(3.0);
    ASSERT_TRUE(f);
    EXPECT_EQ(f->index, static_cast<std::uint64_t>(n));
    EXPECT_EQ(f->device, "Image_Reference");
    EXPECT_EQ(f->width, 640);
    EXPECT_EQ(f->height, 480);
    EXPECT_TRUE(f->pixels == pixelsOf(n, 640, 480)) << "pixel data differ";
    EXPECT_EQ(f->spacing_x_mm, 0.2f);
    EXPECT_EQ(f->spacing_y_mm, 0.25f);
    EXPECT_NEAR(f->t_s, 100.0 + 0.1 * n, 1e-6);
    expectFloatEqual(f->image_to_reference, imageMatrixOf(n, 640, 480, 0.2, 0.25), 1e-6 * 500);  // re-normalised axes
    EXPECT_EQ(f->pose_source, PoseSource::Transform);
    EXPECT_NEAR(f->pose_offset_s, 0.0, 1e-9);
    expectFloatEqual(f->probe_to_reference, poseOf(n));
    EXPECT_FALSE(c.client.takeFrame()) << "a frame is handed out once";
  }
  ASSERT_TRUE(waitUntil([&] { return c.client.counters().transforms == 3; }));
  const auto k = c.client.counters();
  EXPECT_EQ(k.images, 3u);
  EXPECT_EQ(k.taken, 3u);
  EXPECT_EQ(k.dropped, 0u);
  EXPECT_EQ(k.bad, 0u);
  EXPECT_EQ(k.rejected, 0u);
  ASSERT_TRUE(c.client.latestTransform("ProbeToReference"));
  expectFloatEqual(c.client.latestTransform("ProbeToReference")->matrix, poseOf(3));
}

TEST(IgtlClient, PoseFromTheNearestTransformOrTheImageMatrix) {
  Connected c;
  // Transforms at 10.0, 10.1, 10.2; an image stamped 10.12 takes the one at 10.1.
  for (int n = 0; n < 3; ++n) c.server.send(igtl_test::transformMessage("ProbeToReference", poseOf(n), 10.0 + 0.1 * n));
  c.server.send(igtl_test::transformMessage("StylusToReference", poseOf(7), 10.0));  // another tool: kept, not used for frames
  ASSERT_TRUE(waitUntil([&] { return c.client.counters().transforms == 4; }));
  c.server.send(igtl_test::imageMessage("Image_Reference", 64, 48, pixelsOf(5, 64, 48), 0.2, 0.25, imageMatrixOf(5, 64, 48, 0.2, 0.25), 10.12));
  std::optional<ReceivedFrame> f = c.client.waitFrame(3.0);
  ASSERT_TRUE(f);
  EXPECT_EQ(f->pose_source, PoseSource::Transform);
  EXPECT_NEAR(f->pose_offset_s, -0.02, 1e-6);
  expectFloatEqual(f->probe_to_reference, poseOf(1));
  ASSERT_TRUE(c.client.latestTransform("StylusToReference"));
  expectFloatEqual(c.client.latestTransform("StylusToReference")->matrix, poseOf(7));

  // No probe transform within max_pose_offset_s (0.2 s): the pose comes from the image's matrix.
  c.server.send(igtl_test::imageMessage("Image_Reference", 64, 48, pixelsOf(6, 64, 48), 0.2, 0.25, imageMatrixOf(6, 64, 48, 0.2, 0.25), 20.0));
  f = c.client.waitFrame(3.0);
  ASSERT_TRUE(f);
  EXPECT_EQ(f->pose_source, PoseSource::ImageMatrix);
  EXPECT_LT((f->probe_to_reference - poseOf(6)).cwiseAbs().maxCoeff(), 1e-3) << "mm";
}

TEST(IgtlClient, AnUntakenFrameIsReplacedByTheNewestAndCountedDropped) {
  Connected c;
  for (int n = 1; n <= 3; ++n) c.sendFrame(n, 0.1 * n);
  ASSERT_TRUE(waitUntil([&] { return c.client.counters().transforms == 3; }));
  const std::optional<ReceivedFrame> f = c.client.takeFrame();
  ASSERT_TRUE(f);
  EXPECT_EQ(f->index, 3u);
  EXPECT_TRUE(f->pixels == pixelsOf(3, 64, 48));
  EXPECT_EQ(c.client.counters().dropped, 2u);
}

TEST(IgtlClient, MalformedShortAndCrcBrokenMessagesAreCountedAndSkipped) {
  IgtlClientConfig cfg;
  cfg.max_body_bytes = 1 << 20;
  Connected c(cfg);
  // 1. A CRC-broken IMAGE: one pixel flipped after packing.
  {
    auto msg = igtl_test::imageMessage("Image_Reference", 64, 48, pixelsOf(1, 64, 48), 0.2, 0.25, imageMatrixOf(1, 64, 48, 0.2, 0.25), 1.0);
    static_cast<unsigned char*>(msg->GetPackBodyPointer())[IGTL_IMAGE_HEADER_SIZE + 10] ^= 0x5a;
    c.server.send(msg);
  }
  // 2. A TRANSFORM with a body of 40 bytes instead of 48 (a consistent header and CRC).
  {
    auto msg = igtl_test::transformMessage("ProbeToReference", poseOf(1), 1.0);
    auto* raw = static_cast<unsigned char*>(msg->GetPackPointer());
    const std::uint64_t n = 40;
    const std::uint64_t crc = crc64(raw + IGTL_HEADER_SIZE, n, 0);
    for (int i = 0; i < 8; ++i) {
      raw[42 + i] = static_cast<unsigned char>(n >> (56 - 8 * i));
      raw[50 + i] = static_cast<unsigned char>(crc >> (56 - 8 * i));
    }
    c.server.sendRaw(raw, IGTL_HEADER_SIZE + n);
  }
  // 3. An IMAGE whose body (consistent CRC) is shorter than its pixels.
  {
    auto msg = igtl_test::imageMessage("Image_Reference", 64, 48, pixelsOf(1, 64, 48), 0.2, 0.25, imageMatrixOf(1, 64, 48, 0.2, 0.25), 1.0);
    auto* raw = static_cast<unsigned char*>(msg->GetPackPointer());
    const std::uint64_t n = IGTL_IMAGE_HEADER_SIZE + 100;
    const std::uint64_t crc = crc64(raw + IGTL_HEADER_SIZE, n, 0);
    for (int i = 0; i < 8; ++i) {
      raw[42 + i] = static_cast<unsigned char>(n >> (56 - 8 * i));
      raw[50 + i] = static_cast<unsigned char>(crc >> (56 - 8 * i));
    }
    c.server.sendRaw(raw, IGTL_HEADER_SIZE + n);
  }
  // 4. An int16 IMAGE (rejected), an IMAGE of another device and a STRING-like unknown type (skipped).
  c.server.send(igtl_test::imageMessage("Image_Reference", 32, 24, std::vector<std::uint8_t>(32 * 24 * 2, 9), 0.2, 0.2,
                                        Eigen::Matrix4d::Identity(), 1.0, igtl::ImageMessage::TYPE_INT16));
  c.server.send(igtl_test::imageMessage("Doppler_Reference", 64, 48, pixelsOf(9, 64, 48), 0.2, 0.25, Eigen::Matrix4d::Identity(), 1.0));
  {
    auto msg = igtl_test::transformMessage("Whatever", poseOf(1), 1.0);  // re-typed as an unknown "FOO" message
    auto* raw = static_cast<unsigned char*>(msg->GetPackPointer());
    std::memset(raw + 2, 0, IGTL_HEADER_TYPE_SIZE);
    std::memcpy(raw + 2, "FOO", 3);
    c.server.sendRaw(raw, static_cast<std::size_t>(msg->GetPackSize()));
  }
  // 5. A good frame after all that arrives intact: the stream stayed in step.
  c.sendFrame(2, 2.0);
  const std::optional<ReceivedFrame> f = c.client.waitFrame(3.0);
  ASSERT_TRUE(f);
  EXPECT_TRUE(f->pixels == pixelsOf(2, 64, 48));
  expectFloatEqual(f->probe_to_reference, poseOf(2));
  ASSERT_TRUE(waitUntil([&] { return c.client.counters().transforms == 1; }));
  auto k = c.client.counters();
  EXPECT_EQ(k.bad, 3u);
  EXPECT_EQ(k.rejected, 1u);
  EXPECT_EQ(k.skipped, 2u);
  EXPECT_EQ(k.images, 1u);
  EXPECT_EQ(k.disconnects, 0u);

  // 6. A header announcing a body beyond the limit: bad, the connection is dropped, the client reconnects.
  {
    auto msg = igtl_test::transformMessage("ProbeToReference", poseOf(1), 1.0);
    auto* raw = static_cast<unsigned char*>(msg->GetPackPointer());
    const std::uint64_t n = std::uint64_t{1} << 40;
    for (int i = 0; i < 8; ++i) raw[42 + i] = static_cast<unsigned char>(n >> (56 - 8 * i));
    c.server.sendRaw(raw, IGTL_HEADER_SIZE);
  }
  ASSERT_TRUE(waitUntil([&] { return c.client.counters().disconnects == 1; }));
  EXPECT_EQ(c.client.counters().bad, 4u);
  EXPECT_NE(c.client.lastError().find("announces a body"), std::string::npos) << c.client.lastError();
  c.server.dropClient();
  ASSERT_TRUE(c.server.accept());
  ASSERT_TRUE(waitUntil([&] { return c.client.state() == IgtlLinkState::Connected; }));
  c.sendFrame(3, 3.0);
  ASSERT_TRUE(c.client.waitFrame(3.0));
  EXPECT_EQ(c.client.counters().connections, 2u);
}

namespace {

/// The OpenIGTLink 3 form (header version 2) of a packed version-1 message:
/// a 12-byte extended header, the content, an empty meta data header (2 bytes).
std::vector<unsigned char> asVersion2(igtl::MessageBase* msg) {
  const std::size_t content = static_cast<std::size_t>(msg->GetPackBodySize());
  const unsigned char ext[12] = {0, 12, 0, 2, 0, 0, 0, 0, 0, 0, 0, 42};  // sizes 12, 2 and 0; message id 42
  std::vector<unsigned char> out(IGTL_HEADER_SIZE + sizeof ext + content + 2, 0);  // ends with the meta data header: 0 entries
  std::memcpy(out.data(), msg->GetPackPointer(), IGTL_HEADER_SIZE);
  std::memcpy(out.data() + IGTL_HEADER_SIZE, ext, sizeof ext);
  std::memcpy(out.data() + IGTL_HEADER_SIZE + sizeof ext, msg->GetPackBodyPointer(), content);
  const std::uint64_t n = out.size() - IGTL_HEADER_SIZE;
  const std::uint64_t crc = crc64(out.data() + IGTL_HEADER_SIZE, n, 0);
  out[0] = 0;
  out[1] = 2;
  for (int i = 0; i < 8; ++i) {
    out[42 + i] = static_cast<unsigned char>(n >> (56 - 8 * i));
    out[50 + i] = static_cast<unsigned char>(crc >> (56 - 8 * i));
  }
  return out;
}

}  // namespace

TEST(IgtlClient, HeaderVersion2MessagesAreReadToo) {
  Connected c;
  auto image = igtl_test::imageMessage("Image_Reference", 64, 48, pixelsOf(4, 64, 48), 0.2, 0.25, imageMatrixOf(4, 64, 48, 0.2, 0.25), 3.0);
  auto probe = igtl_test::transformMessage("ProbeToReference", poseOf(4), 3.0);
  std::vector<unsigned char> v2 = asVersion2(image);
  c.server.sendRaw(v2.data(), v2.size());
  v2 = asVersion2(probe);
  c.server.sendRaw(v2.data(), v2.size());
  const std::optional<ReceivedFrame> f = c.client.waitFrame(3.0);
  ASSERT_TRUE(f);
  EXPECT_TRUE(f->pixels == pixelsOf(4, 64, 48));
  EXPECT_EQ(f->pose_source, PoseSource::Transform);
  expectFloatEqual(f->probe_to_reference, poseOf(4));
  // A version-2 message with a broken CRC is bad.
  v2 = asVersion2(probe);
  v2[IGTL_HEADER_SIZE + 20] ^= 1;
  c.server.sendRaw(v2.data(), v2.size());
  ASSERT_TRUE(waitUntil([&] { return c.client.counters().bad == 1; }));
  EXPECT_NE(c.client.lastError().find("CRC"), std::string::npos) << c.client.lastError();
}

TEST(IgtlClient, RejectedImageTypeSaysWhy) {
  Connected c;
  c.server.send(igtl_test::imageMessage("Image_Reference", 8, 8, std::vector<std::uint8_t>(8 * 8 * 4, 1), 1.0, 1.0,
                                        Eigen::Matrix4d::Identity(), 1.0, igtl::ImageMessage::TYPE_FLOAT32));
  ASSERT_TRUE(waitUntil([&] { return c.client.counters().rejected == 1; }));
  EXPECT_NE(c.client.lastError().find("only uint8"), std::string::npos) << c.client.lastError();
  EXPECT_FALSE(c.client.takeFrame());
}

TEST(IgtlClient, ServerDisconnectMidMessageIsReportedAndNeverBlocks) {
  IgtlClientConfig cfg;
  cfg.reconnect = false;
  Connected c(cfg);
  c.sendFrame(1, 1.0);
  ASSERT_TRUE(c.client.waitFrame(3.0));
  // Half an IMAGE, then the server goes away.
  auto msg = igtl_test::imageMessage("Image_Reference", 64, 48, pixelsOf(2, 64, 48), 0.2, 0.25, imageMatrixOf(2, 64, 48, 0.2, 0.25), 1.1);
  c.server.sendRaw(msg->GetPackPointer(), static_cast<std::size_t>(msg->GetPackSize() / 2));
  c.server.dropClient();
  ASSERT_TRUE(waitUntil([&] { return c.client.state() == IgtlLinkState::Lost; }));
  const auto k = c.client.counters();
  EXPECT_EQ(k.disconnects, 1u);
  EXPECT_EQ(k.bad, 1u);
  EXPECT_NE(c.client.lastError().find("cut short"), std::string::npos) << c.client.lastError();
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(c.client.takeFrame());
  const double take_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(take_ms, 5.0);
  c.client.stop();
  EXPECT_EQ(c.client.state(), IgtlLinkState::Stopped);
}

TEST(IgtlClient, NoServerIsAStateNotAnException) {
  IgtlClientConfig cfg;
  cfg.port = igtl_test::freePort();  // nobody listens there
  IgtlClient client(cfg);
  client.start();
  EXPECT_FALSE(client.waitConnected(0.3));
  EXPECT_EQ(client.state(), IgtlLinkState::Connecting);
  EXPECT_NE(client.lastError().find("cannot connect"), std::string::npos) << client.lastError();
  EXPECT_FALSE(client.takeFrame());
}

TEST(IgtlClient, UrlGivesHostPortAndDevices) {
  using sonospine::stream::parseIgtlUrl;
  IgtlClientConfig c = parseIgtlUrl("igtl://192.168.1.20");
  EXPECT_EQ(c.host, "192.168.1.20");
  EXPECT_EQ(c.port, 18944);
  EXPECT_EQ(c.image_device, "Image_Reference");
  EXPECT_EQ(c.probe_device, "ProbeToReference");
  c = parseIgtlUrl("igtl://plus-host:18945?image=Image_Tracker&transform=ProbeToTracker");
  EXPECT_EQ(c.host, "plus-host");
  EXPECT_EQ(c.port, 18945);
  EXPECT_EQ(c.image_device, "Image_Tracker");
  EXPECT_EQ(c.probe_device, "ProbeToTracker");
  for (const char* bad : {"", "igtl://", "igtl://:18944", "http://host:18944", "igtl://host:0", "igtl://host:70000", "igtl://host:12ab",
                          "igtl://host:", "igtl://host?colour=red", "igtl://host?image=", "igtl://host/path"}) {
    SCOPED_TRACE(bad);
    try {
      parseIgtlUrl(bad);
      ADD_FAILURE() << "accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("igtl://HOST[:PORT]"), std::string::npos) << e.what();
    }
  }
}
