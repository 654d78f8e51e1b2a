// IgtlServer against an independent receiver written with OpenIGTLink's client
// API (igtl::ClientSocket, igtl::MessageHeader, IMAGE/TRANSFORM unpack with the
// CRC check): what arrives is what was published; a client that does not read
// never blocks publish() nor starves another client.
#include <gtest/gtest.h>
#include <igtlClientSocket.h>
#include <igtlImageMessage.h>
#include <igtlMessageHeader.h>
#include <igtlTransformMessage.h>

#include <Eigen/Geometry>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <cstring>
#include <thread>

#include "sonospine/stream/igtl_server.hpp"

using namespace std::chrono_literals;
using sonospine::stream::IgtlFrame;
using sonospine::stream::IgtlServer;
using sonospine::stream::IgtlServerConfig;

namespace {

IgtlFrame frameNumber(int n) {
  IgtlFrame f;
  f.t_s = 0.1 * n;
  f.width = 640;
  f.height = 480;
  f.pixels.resize(640 * 480);
  for (std::size_t i = 0; i < f.pixels.size(); ++i) f.pixels[i] = static_cast<std::uint8_t>((i * 7 + static_cast<std::size_t>(n)) % 251);
  f.spacing_x_mm = 0.125;
  f.spacing_y_mm = 0.0625;
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.2 + 0.01 * n, Eigen::Vector3d(0.3, -0.5, 0.8).normalized()).toRotationMatrix();
  const Eigen::Vector3d p(0.41 + 0.001 * n, -0.2, 0.12);
  f.image_to_reference = sonospine::stream::imageToReference(R, p, f.width, f.height, f.spacing_x_mm, f.spacing_y_mm, 320.0);
  f.probe_to_reference = sonospine::stream::probeToReference(R, p);
  return f;
}

struct Received {
  std::string image_device, transform_device;
  int size[3] = {0, 0, 0};
  float spacing[3] = {0, 0, 0};
  int scalar_type = 0;
  igtl::Matrix4x4 image_matrix{}, transform{};
  std::vector<std::uint8_t> pixels;
  double image_time = 0;
};

// Reads one IMAGE and the TRANSFORM after it; CRC-checked unpack.
bool receivePair(igtl::ClientSocket* socket, Received& out) {
  bool have_image = false, have_transform = false;
  while (!(have_image && have_transform)) {
    igtl::MessageHeader::Pointer header = igtl::MessageHeader::New();
    header->InitPack();
    if (socket->Receive(header->GetPackPointer(), header->GetPackSize()) != header->GetPackSize()) return false;
    header->Unpack();
    if (std::strcmp(header->GetDeviceType(), "IMAGE") == 0) {
      igtl::ImageMessage::Pointer msg = igtl::ImageMessage::New();
      msg->SetMessageHeader(header);
      msg->AllocatePack();
      if (socket->Receive(msg->GetPackBodyPointer(), msg->GetPackBodySize()) != msg->GetPackBodySize()) return false;
      const int c = msg->Unpack(1);
      EXPECT_TRUE(c & igtl::MessageHeader::UNPACK_BODY) << "IMAGE body failed its CRC";
      out.image_device = msg->GetDeviceName();
      msg->GetDimensions(out.size);
      msg->GetSpacing(out.spacing);
      out.scalar_type = msg->GetScalarType();
      msg->GetMatrix(out.image_matrix);
      const auto* px = static_cast<const std::uint8_t*>(msg->GetScalarPointer());
      out.pixels.assign(px, px + msg->GetImageSize());
      igtl::TimeStamp::Pointer ts = igtl::TimeStamp::New();
      msg->GetTimeStamp(ts);
      out.image_time = ts->GetTimeStamp();
      have_image = true;
    } else if (std::strcmp(header->GetDeviceType(), "TRANSFORM") == 0) {
      igtl::TransformMessage::Pointer msg = igtl::TransformMessage::New();
      msg->SetMessageHeader(header);
      msg->AllocatePack();
      if (socket->Receive(msg->GetPackBodyPointer(), msg->GetPackBodySize()) != msg->GetPackBodySize()) return false;
      const int c = msg->Unpack(1);
      EXPECT_TRUE(c & igtl::MessageHeader::UNPACK_BODY) << "TRANSFORM body failed its CRC";
      out.transform_device = msg->GetDeviceName();
      msg->GetMatrix(out.transform);
      have_transform = true;
    } else {
      ADD_FAILURE() << "unexpected message type " << header->GetDeviceType();
      socket->Skip(header->GetBodySizeToRead(), 0);
    }
  }
  return true;
}

void expectMatrix(const igtl::Matrix4x4& got, const Eigen::Matrix4d& want, double tol) {
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) EXPECT_NEAR(got[r][c], want(r, c), tol) << "element " << r << "," << c;
}

// A client connected to `server`, once the server has accepted it (null if it never did).
igtl::ClientSocket::Pointer connectClient(const IgtlServer& server) {
  const std::size_t before = server.clientCount();
  igtl::ClientSocket::Pointer socket = igtl::ClientSocket::New();
  if (socket->ConnectToServer("127.0.0.1", server.port()) != 0) return nullptr;
  const auto until = std::chrono::steady_clock::now() + 5s;
  while (server.clientCount() <= before && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(1ms);
  return server.clientCount() > before ? socket : nullptr;
}

}  // namespace

TEST(IgtlServer, ClientReceivesImagesAndTransformsAsPublished) {
  IgtlServerConfig cfg;
  cfg.port = 0;
  IgtlServer server(cfg);
  server.start();
  ASSERT_GT(server.port(), 0);
  igtl::ClientSocket::Pointer socket = connectClient(server);
  ASSERT_TRUE(socket.IsNotNull()) << "the server did not accept the client";
  socket->SetReceiveTimeout(5000);

  for (int n = 1; n <= 3; ++n) {
    SCOPED_TRACE(n);
    const IgtlFrame f = frameNumber(n);
    EXPECT_TRUE(server.publish(f));
    Received r;
    ASSERT_TRUE(receivePair(socket, r));
    EXPECT_EQ(r.image_device, "Image");
    EXPECT_EQ(r.transform_device, "ProbeToReference");
    EXPECT_EQ(r.size[0], 640);
    EXPECT_EQ(r.size[1], 480);
    EXPECT_EQ(r.size[2], 1);
    EXPECT_EQ(r.scalar_type, igtl::ImageMessage::TYPE_UINT8);
    EXPECT_FLOAT_EQ(r.spacing[0], 0.125f);
    EXPECT_FLOAT_EQ(r.spacing[1], 0.0625f);
    EXPECT_TRUE(r.pixels == f.pixels) << "pixel data differ";
    EXPECT_NEAR(r.image_time, f.t_s, 1e-6);
    expectMatrix(r.image_matrix, f.image_to_reference, 1e-3);  // float on the wire; mm
    expectMatrix(r.transform, f.probe_to_reference, 1e-3);
  }
  // The image's geometry: i along x_E, j along z_E, the top row's centre on the probe face.
  const IgtlFrame f = frameNumber(1);
  // Pixel (column 320, row 0) = centre + i (320 - 319.5) sx + j (0 - 239.5) sy.
  const Eigen::Vector3d top_centre = f.image_to_reference.block<3, 1>(0, 3) +
                                     f.image_to_reference.block<3, 1>(0, 0) * (0.5 * f.spacing_x_mm) -
                                     f.image_to_reference.block<3, 1>(0, 1) * (0.5 * (f.height - 1) * f.spacing_y_mm);
  EXPECT_LT((top_centre - f.probe_to_reference.block<3, 1>(0, 3)).norm(), 1e-9);
  // The sender counts a frame once its last byte is written, which may be just after the client has read it.
  const auto until = std::chrono::steady_clock::now() + 2s;
  while (server.counters().sent < 3 && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(1ms);
  EXPECT_EQ(server.counters().sent, 3u);
  socket->CloseSocket();
  server.stop();
}

TEST(IgtlServer, ASlowClientNeverBlocksPublishAndFramesAreDropped) {
  IgtlServerConfig cfg;
  cfg.port = 0;
  cfg.queue_capacity = 4;
  IgtlServer server(cfg);
  server.start();
  igtl::ClientSocket::Pointer socket = connectClient(server);
  ASSERT_TRUE(socket.IsNotNull()) << "the server did not accept the client";
  // The client reads nothing: the socket buffers fill and the sender waits on the socket; publish must not.
  const IgtlFrame f = frameNumber(1);
  double worst_ms = 0;
  for (int n = 0; n < 300; ++n) {
    const auto t0 = std::chrono::steady_clock::now();
    server.publish(f);
    worst_ms = std::max(worst_ms, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  const auto c = server.counters();
  std::cerr << "300 frames published, " << c.sent << " sent, " << c.dropped << " dropped, slowest publish " << worst_ms << " ms\n";
  EXPECT_EQ(c.published, 300u);
  EXPECT_GT(c.dropped, 200u);          // 300 x 300 kB cannot sit in loopback buffers
  EXPECT_LT(worst_ms, 50.0);           // a copy into the queue, never the network
  // Reading now: frames arrive intact (the oldest dropped, not torn).
  socket->SetReceiveTimeout(5000);
  Received r;
  ASSERT_TRUE(receivePair(socket, r));
  EXPECT_TRUE(r.pixels == f.pixels);
  socket->CloseSocket();
  server.stop();
}

TEST(IgtlServer, StopReturnsWhileAStalledClientKeepsItsConnection) {
  // The sender is blocked on a full socket of a client that neither reads nor
  // closes; stop() must not wait for the network.
  IgtlServerConfig cfg;
  cfg.port = 0;
  IgtlServer server(cfg);
  server.start();
  igtl::ClientSocket::Pointer socket = connectClient(server);
  ASSERT_TRUE(socket.IsNotNull()) << "the server did not accept the client";
  const IgtlFrame f = frameNumber(1);
  // Publish until the sender stops making progress: the loopback buffers are full.
  std::uint64_t sent_before = 0;
  for (int round = 0; round < 200; ++round) {
    for (int n = 0; n < 8; ++n) server.publish(f);
    std::this_thread::sleep_for(20ms);
    const std::uint64_t sent = server.counters().sent;
    if (round > 5 && sent == sent_before) break;
    sent_before = sent;
  }
  ASSERT_EQ(server.counters().sent, sent_before) << "the client's buffers never filled";
  const auto t0 = std::chrono::steady_clock::now();
  server.stop();
  const double stop_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::cerr << sent_before << " frames sent before the sender stalled; stop() took " << stop_s << " s\n";
  EXPECT_LT(stop_s, 5.0);  // a liveness bound (the sender waits in 50 ms slices), not a timing goal
  EXPECT_FALSE(server.clientConnected());
  socket->CloseSocket();
}

TEST(IgtlServer, ListensOnThisMachineOnlyUnlessToldOtherwise) {
  IgtlServerConfig cfg;
  EXPECT_EQ(cfg.bind_address, "127.0.0.1");
  cfg.port = 0;
  IgtlServer server(cfg);
  server.start();
  // The kernel's table of listening sockets: the port is bound to 127.0.0.1 (0100007F), not 0.0.0.0.
  std::ifstream tcp("/proc/net/tcp");
  char port_hex[8];
  std::snprintf(port_hex, sizeof port_hex, "%04X", server.port());
  bool loopback = false, any = false;
  for (std::string line; std::getline(tcp, line);) {
    loopback |= line.find("0100007F:" + std::string(port_hex)) != std::string::npos;
    any |= line.find("00000000:" + std::string(port_hex)) != std::string::npos;
  }
  EXPECT_TRUE(loopback);
  EXPECT_FALSE(any);
  server.stop();
  IgtlServerConfig bad;
  bad.bind_address = "localhost:1";
  IgtlServer refused(bad);
  try {
    refused.start();
    FAIL() << "a bad bind address was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("'localhost:1' is not an IPv4 address"), std::string::npos) << e.what();
  }
}

TEST(IgtlServer, APortInUseIsAClearError) {
  IgtlServerConfig cfg;
  cfg.port = 0;
  IgtlServer first(cfg);
  first.start();
  IgtlServerConfig same;
  same.port = first.port();
  IgtlServer second(same);
  try {
    second.start();
    FAIL() << "a second server listened on the same port";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot listen on port " + std::to_string(first.port())), std::string::npos) << e.what();
  }
  EXPECT_FALSE(second.clientConnected());
  second.stop();  // never started: a no-op
  first.stop();
}

TEST(IgtlServer, AStalledClientDoesNotStarveAnotherOne) {
  IgtlServerConfig cfg;
  cfg.port = 0;
  cfg.queue_capacity = 4;
  IgtlServer server(cfg);
  server.start();
  igtl::ClientSocket::Pointer stalled = connectClient(server);  // connects and never reads
  ASSERT_TRUE(stalled.IsNotNull()) << "the server did not accept the first client";
  igtl::ClientSocket::Pointer reader = connectClient(server);
  ASSERT_TRUE(reader.IsNotNull()) << "the server did not accept the second client";
  ASSERT_EQ(server.clientCount(), 2u);
  reader->SetReceiveTimeout(5000);
  // 80 frames of 300 kB (24 MB) cannot all sit in the stalled client's loopback buffers.
  const int frames = 80;
  int received = 0;
  double slowest_ms = 0;
  for (int n = 1; n <= frames; ++n) {
    const IgtlFrame f = frameNumber(n);
    server.publish(f);
    const auto t0 = std::chrono::steady_clock::now();
    Received r;
    if (!receivePair(reader, r)) break;
    slowest_ms = std::max(slowest_ms, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    EXPECT_NEAR(r.image_time, f.t_s, 1e-6) << "frame " << n << " arrived out of order";
    if (!(r.pixels == f.pixels)) ADD_FAILURE() << "frame " << n << ": pixel data differ";
    ++received;
  }
  const auto c = server.counters();
  std::cerr << frames << " frames published; the reading client received " << received << " (slowest " << slowest_ms
            << " ms), " << c.sent << " sent in all, " << c.dropped << " dropped (the stalled client's)\n";
  EXPECT_EQ(received, frames);
  EXPECT_GT(c.dropped, 0u);                   // the stalled client's queue overflowed
  EXPECT_LT(c.sent, 2u * frames);             // so it did not get every frame
  EXPECT_EQ(server.clientCount(), 2u);        // skipped, not closed: within its stall timeout
  stalled->CloseSocket();
  reader->CloseSocket();
  server.stop();
}

TEST(IgtlServer, AClientThatStaysStalledIsClosedAndTheOthersStay) {
  IgtlServerConfig cfg;
  cfg.port = 0;
  cfg.stall_timeout_s = 0.5;
  cfg.max_clients = 2;
  IgtlServer server(cfg);
  server.start();
  igtl::ClientSocket::Pointer stalled = connectClient(server);
  igtl::ClientSocket::Pointer reader = connectClient(server);
  ASSERT_TRUE(stalled.IsNotNull() && reader.IsNotNull());
  // A third connection is over max_clients: closed at once, the two kept.
  igtl::ClientSocket::Pointer third = igtl::ClientSocket::New();
  ASSERT_EQ(third->ConnectToServer("127.0.0.1", server.port()), 0);
  reader->SetReceiveTimeout(5000);
  const auto until = std::chrono::steady_clock::now() + 10s;
  int n = 0;
  while (server.counters().stalled == 0 && std::chrono::steady_clock::now() < until) {
    server.publish(frameNumber(++n));
    Received r;
    ASSERT_TRUE(receivePair(reader, r)) << "the reading client stopped receiving at frame " << n;
    std::this_thread::sleep_for(20ms);
  }
  const auto c = server.counters();
  std::cerr << n << " frames until the stalled client was closed; refused " << c.refused << "\n";
  EXPECT_EQ(c.stalled, 1u);
  EXPECT_EQ(c.refused, 1u);
  EXPECT_EQ(server.clientCount(), 1u);
  // The reader still receives.
  server.publish(frameNumber(++n));
  Received r;
  ASSERT_TRUE(receivePair(reader, r));
  EXPECT_NEAR(r.image_time, 0.1 * n, 1e-6);
  third->CloseSocket();
  stalled->CloseSocket();
  reader->CloseSocket();
  server.stop();
}
