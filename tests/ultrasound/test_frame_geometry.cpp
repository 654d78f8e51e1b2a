// One B-mode frame geometry across the stages: the simulator renders it, the
// detectors take it, tracked frames map it into the probe frame and the
// OpenIGTLink server announces it (received here with OpenIGTLink's own
// client API, independent of the server's code).
#include <gtest/gtest.h>
#include <igtlClientSocket.h>
#include <igtlImageMessage.h>
#include <igtlMessageHeader.h>

#include <Eigen/Core>
#include <chrono>
#include <cstring>
#include <thread>

#include "sonospine/imaging/tracked_frame.hpp"
#include "sonospine/perception/spinous_detector.hpp"
#include "sonospine/sim/ultrasound_simulator.hpp"
#include "sonospine/stream/igtl_server.hpp"

using namespace sonospine;
using namespace std::chrono_literals;

namespace {

const sim::Anatomy& anatomy() {
  static const sim::Anatomy a(sim::builtinSubject("subject-1"));
  return a;
}

/// A frame of the simulator over L3, 10 N.
sim::UltrasoundFrame renderedFrame(const sim::UltrasoundSimulator& us) {
  const double y = anatomy().vertebrae()[static_cast<std::size_t>(sim::levelIndex("L3"))].spinous_tip.y();
  const sim::ProbePose pose = sim::probePoseOnBack(anatomy(), y, 0.0, 0.0, 0.0, 10.0);
  sim::UltrasoundWorkspace ws(3);
  return us.render(anatomy(), pose.R_E, pose.p_E, 0.0, 10.0, ws);
}

/// The size and spacing of the next IMAGE message on `socket` (CRC-checked); false if none arrives.
bool receiveImageGeometry(igtl::ClientSocket* socket, int size[3], float spacing[3]) {
  for (int messages = 0; messages < 4; ++messages) {
    igtl::MessageHeader::Pointer header = igtl::MessageHeader::New();
    header->InitPack();
    if (socket->Receive(header->GetPackPointer(), header->GetPackSize()) != header->GetPackSize()) return false;
    header->Unpack();
    if (std::strcmp(header->GetDeviceType(), "IMAGE") != 0) {
      socket->Skip(header->GetBodySizeToRead(), 0);
      continue;
    }
    igtl::ImageMessage::Pointer msg = igtl::ImageMessage::New();
    msg->SetMessageHeader(header);
    msg->AllocatePack();
    if (socket->Receive(msg->GetPackBodyPointer(), msg->GetPackBodySize()) != msg->GetPackBodySize()) return false;
    if (!(msg->Unpack(1) & igtl::MessageHeader::UNPACK_BODY)) return false;
    msg->GetDimensions(size);
    msg->GetSpacing(spacing);
    return true;
  }
  return false;
}

}  // namespace

TEST(FrameGeometry, IsTheDesignFrame) {
  // DESIGN section 3: 640 x 480 pixels over 80 mm x 60 mm, column 320 on the centre line.
  const imaging::BModeGeometry& g = imaging::kScannerGeometry;
  EXPECT_EQ(g.width_px, 640);
  EXPECT_EQ(g.height_px, 480);
  EXPECT_DOUBLE_EQ(g.width_px * g.pixel_mm, 80.0);
  EXPECT_DOUBLE_EQ(g.height_px * g.pixel_mm, 60.0);
  EXPECT_DOUBLE_EQ(g.lateral_mm(320.0), 0.0);
  EXPECT_DOUBLE_EQ(g.lateral_mm(0.0), -40.0);
  EXPECT_DOUBLE_EQ(g.depth_mm(480.0), 60.0);
}

TEST(FrameGeometry, SimulatorDetectorsAndTrackedFramesAgree) {
  const sim::UltrasoundSimulator us;
  const imaging::BModeGeometry& g = us.config().geometry;
  EXPECT_EQ(g, imaging::kScannerGeometry);
  EXPECT_EQ(perception::ClassicalDetector().geometry(), g);
  EXPECT_EQ(perception::HeatmapDetectorOptions().geometry, g);
  const sim::UltrasoundFrame f = renderedFrame(us);
  EXPECT_EQ(f.image.cols, imaging::kImageWidth);
  EXPECT_EQ(f.image.rows, imaging::kImageHeight);
  // A point of the image plane: the simulator's pixel, mapped back by the
  // tracked frames' ImageToProbe, is the point again (mm in frame E).
  const Eigen::Matrix4d image_to_probe = imaging::defaultImageToProbe();
  for (const Eigen::Vector2d& xz_m :
       {Eigen::Vector2d(0.0, 0.0), Eigen::Vector2d(-0.031, 0.012), Eigen::Vector2d(0.017, 0.055)}) {
    const Eigen::Vector2d uv = us.pixelOf(xz_m.x(), xz_m.y());
    const Eigen::Vector4d p = image_to_probe * Eigen::Vector4d(uv.x(), uv.y(), 0.0, 1.0);
    EXPECT_NEAR(p.x(), 1e3 * xz_m.x(), 1e-9);
    EXPECT_NEAR(p.y(), 0.0, 1e-12);
    EXPECT_NEAR(p.z(), 1e3 * xz_m.y(), 1e-9);
    EXPECT_NEAR(us.lateralOffset_mm(uv.x()), 1e3 * xz_m.x(), 1e-9);
  }
}

TEST(FrameGeometry, ServerAnnouncesTheSimulatorsSpacing) {
  const sim::UltrasoundSimulator us;
  const sim::UltrasoundFrame f = renderedFrame(us);
  stream::IgtlServerConfig cfg;
  cfg.port = 0;
  stream::IgtlServer server(cfg);
  server.start();
  ASSERT_GT(server.port(), 0);
  igtl::ClientSocket::Pointer socket = igtl::ClientSocket::New();
  ASSERT_EQ(socket->ConnectToServer("127.0.0.1", server.port()), 0);
  const auto until = std::chrono::steady_clock::now() + 5s;
  while (!server.clientConnected() && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(1ms);
  ASSERT_TRUE(server.clientConnected());
  socket->SetReceiveTimeout(5000);

  // The frame as the scan hands it over: pixels and time, size and spacing left to the defaults.
  stream::IgtlFrame out;
  out.t_s = 1.0;
  out.pixels.assign(f.image.datastart, f.image.dataend);
  server.publish(std::move(out));
  int size[3] = {0, 0, 0};
  float spacing[3] = {0, 0, 0};
  ASSERT_TRUE(receiveImageGeometry(socket, size, spacing));
  EXPECT_EQ(size[0], f.image.cols);
  EXPECT_EQ(size[1], f.image.rows);
  EXPECT_EQ(size[2], 1);
  EXPECT_EQ(spacing[0], static_cast<float>(us.config().geometry.pixel_mm));
  EXPECT_EQ(spacing[1], static_cast<float>(us.config().geometry.pixel_mm));
  socket->CloseSocket();
  server.stop();
}
