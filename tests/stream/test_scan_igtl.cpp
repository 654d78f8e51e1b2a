// sonospine scan --igtl-port end to end: a short simulated scan serves its
// B-mode frames and probe poses to a receiver written with OpenIGTLink's
// client API (CRC-checked unpack); the frames arrive at the image rate with
// the scanner's geometry, each IMAGE matrix agrees with its TRANSFORM, and a
// pixel of the live image lands, in 3D Slicer's RAS, where the saved volume
// (declared LPS) and the sequence file put it.
#include <gtest/gtest.h>
#include <igtlClientSocket.h>
#include <igtlImageMessage.h>
#include <igtlMessageHeader.h>
#include <igtlTransformMessage.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <Eigen/Core>
#include <Eigen/LU>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <string>
#include <thread>
#include <fstream>
#include <vector>

#include "sonospine/io/sequence_file.hpp"
#include "sonospine/io/volume_file.hpp"

using namespace std::chrono_literals;

namespace {

int freePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t n = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n);
  ::close(fd);
  return ntohs(a.sin_port);
}

Eigen::Matrix4d toEigen(const igtl::Matrix4x4& m) {
  Eigen::Matrix4d e;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) e(r, c) = m[r][c];
  return e;
}

struct Pair {
  int size[3] = {0, 0, 0};
  float spacing[3] = {0, 0, 0};
  int scalar_type = 0;
  Eigen::Matrix4d image = Eigen::Matrix4d::Zero(), probe = Eigen::Matrix4d::Zero();
  double t_image = 0, t_probe = 0;
  int max_pixel = 0;
  bool crc_ok = true;
};

bool receivePair(igtl::ClientSocket* socket, Pair& out) {
  bool have_image = false, have_probe = false;
  while (!(have_image && have_probe)) {
    igtl::MessageHeader::Pointer header = igtl::MessageHeader::New();
    header->InitPack();
    if (socket->Receive(header->GetPackPointer(), header->GetPackSize()) != header->GetPackSize()) return false;
    header->Unpack();
    igtl::TimeStamp::Pointer ts = igtl::TimeStamp::New();
    if (std::strcmp(header->GetDeviceType(), "IMAGE") == 0) {
      igtl::ImageMessage::Pointer msg = igtl::ImageMessage::New();
      msg->SetMessageHeader(header);
      msg->AllocatePack();
      if (socket->Receive(msg->GetPackBodyPointer(), msg->GetPackBodySize()) != msg->GetPackBodySize()) return false;
      out.crc_ok = out.crc_ok && (msg->Unpack(1) & igtl::MessageHeader::UNPACK_BODY);
      msg->GetDimensions(out.size);
      msg->GetSpacing(out.spacing);
      out.scalar_type = msg->GetScalarType();
      igtl::Matrix4x4 m;
      msg->GetMatrix(m);
      out.image = toEigen(m);
      msg->GetTimeStamp(ts);
      out.t_image = ts->GetTimeStamp();
      const auto* px = static_cast<const std::uint8_t*>(msg->GetScalarPointer());
      for (int i = 0; i < msg->GetImageSize(); ++i) out.max_pixel = std::max<int>(out.max_pixel, px[i]);
      have_image = true;
    } else if (std::strcmp(header->GetDeviceType(), "TRANSFORM") == 0) {
      igtl::TransformMessage::Pointer msg = igtl::TransformMessage::New();
      msg->SetMessageHeader(header);
      msg->AllocatePack();
      if (socket->Receive(msg->GetPackBodyPointer(), msg->GetPackBodySize()) != msg->GetPackBodySize()) return false;
      out.crc_ok = out.crc_ok && (msg->Unpack(1) & igtl::MessageHeader::UNPACK_BODY);
      igtl::Matrix4x4 m;
      msg->GetMatrix(m);
      out.probe = toEigen(m);
      msg->GetTimeStamp(ts);
      out.t_probe = ts->GetTimeStamp();
      have_probe = true;
    } else {
      return false;
    }
  }
  return true;
}

}  // namespace

TEST(ScanIgtl, ScanServesFramesAndPosesToAnOpenIGTLinkClient) {
  const int port = freePort();
  const std::filesystem::path out = std::filesystem::temp_directory_path() / ("sonospine_igtl_" + std::to_string(::getpid()));
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    const std::string p = std::to_string(port), o = out.string();
    ::execl(SONOSPINE_BIN, SONOSPINE_BIN, "scan", "--sweep-seconds", "2", "--detector", "classical", "--igtl-port", p.c_str(),
            "--out", o.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  igtl::ClientSocket::Pointer socket = igtl::ClientSocket::New();
  bool connected = false;
  for (auto until = std::chrono::steady_clock::now() + 60s; std::chrono::steady_clock::now() < until && !connected;) {
    connected = socket->ConnectToServer("127.0.0.1", port) == 0;
    if (!connected) std::this_thread::sleep_for(50ms);
  }
  ASSERT_TRUE(connected) << "no OpenIGTLink server on port " << port;
  socket->SetReceiveTimeout(60000);  // the approach and descent come before the first frame
  std::vector<Pair> pairs;
  for (int i = 0; i < 12; ++i) {
    Pair p;
    if (!receivePair(socket, p)) break;
    pairs.push_back(p);
  }
  socket->CloseSocket();
  int status = 0;
  ::waitpid(child, &status, 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "sonospine scan failed";
  ASSERT_GE(pairs.size(), 10u) << "frames received";

  // One convention in 3D Slicer: the message is RAS, the files LPS. A pixel through the
  // IMAGE matrix (origin at the image centre) and through the sequence file's
  // ProbeToTracker and ImageToProbe, with the volume's declared space, is one point.
  const sonospine::io::SequenceReadResult seq = sonospine::io::readSequenceFile(out / "scan.seq.mha");
  ASSERT_TRUE(seq.image_to_probe.has_value());
  std::ifstream nrrd(out / "volume.nrrd");
  std::string line, space;
  while (std::getline(nrrd, line) && !line.empty())
    if (line.rfind("space: ", 0) == 0) space = line.substr(7);
  ASSERT_EQ(space, "left-posterior-superior");
  const sonospine::imaging::Volume vol = sonospine::io::readVolume(out / "volume.nrrd");
  int compared = 0;
  for (const Pair& p : pairs) {
    const sonospine::imaging::TrackedFrame* match = nullptr;
    for (const auto& f : seq.frames)
      if (std::abs(f.timestamp_s - p.t_image) < 1e-6) match = &f;
    if (!match) continue;
    for (const auto& [i, j] : {std::pair{100, 200}, std::pair{320, 0}, std::pair{600, 470}}) {
      const Eigen::Vector4d from_centre((i - 0.5 * (p.size[0] - 1)) * p.spacing[0], (j - 0.5 * (p.size[1] - 1)) * p.spacing[1], 0, 1);
      const Eigen::Vector3d ras_live = (p.image * from_centre).head<3>();
      const Eigen::Vector3d lps_file = (match->probe_to_tracker * *seq.image_to_probe * Eigen::Vector4d(i, j, 0, 1)).head<3>();
      const Eigen::Vector3d ras_file(-lps_file.x(), -lps_file.y(), lps_file.z());  // LPS -> RAS, as Slicer reads the NRRD
      EXPECT_LT((ras_live - ras_file).norm(), 1e-2) << "mm, pixel " << i << ", " << j;
      // ... and the saved volume holds data there (covered voxels are at least 1).
      const Eigen::Vector3d idx = vol.pointToIndex(lps_file);
      const int a = static_cast<int>(std::lround(idx.x())), b = static_cast<int>(std::lround(idx.y())),
                c = static_cast<int>(std::lround(idx.z()));
      ASSERT_TRUE(a >= 0 && b >= 0 && c >= 0 && a < vol.size[0] && b < vol.size[1] && c < vol.size[2]);
      EXPECT_GT(vol.at(a, b, c), 0);
    }
    ++compared;
  }
  EXPECT_GE(compared, 5);
  std::filesystem::remove_all(out);

  for (std::size_t i = 0; i < pairs.size(); ++i) {
    SCOPED_TRACE(i);
    const Pair& p = pairs[i];
    EXPECT_TRUE(p.crc_ok);
    EXPECT_EQ(p.size[0], 640);
    EXPECT_EQ(p.size[1], 480);
    EXPECT_EQ(p.size[2], 1);
    EXPECT_EQ(p.scalar_type, igtl::ImageMessage::TYPE_UINT8);
    EXPECT_FLOAT_EQ(p.spacing[0], 0.125f);
    EXPECT_FLOAT_EQ(p.spacing[1], 0.125f);
    EXPECT_GT(p.max_pixel, 0) << "an all-black frame";
    EXPECT_DOUBLE_EQ(p.t_image, p.t_probe);
    // The probe points into the back (z_E down) and sits over the table (x > 100 mm in
    // the tracker frame, so x < -100 mm in RAS), in mm.
    const Eigen::Matrix3d R = p.probe.topLeftCorner<3, 3>();
    EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-5);
    EXPECT_NEAR(R.determinant(), 1.0, 1e-5);  // RAS from LPS is a rotation: no mirror
    EXPECT_LT(R(2, 2), -0.8);
    EXPECT_LT(p.probe(0, 3), -100.0);
    // The image: i along x_E, j along z_E, centre 239.5 rows below the face and half a column left of the centre line.
    EXPECT_LT((p.image.block<3, 1>(0, 0) - R.col(0)).norm(), 1e-5);
    EXPECT_LT((p.image.block<3, 1>(0, 1) - R.col(2)).norm(), 1e-5);
    const Eigen::Vector3d centre = p.probe.block<3, 1>(0, 3) + R.col(0) * (-0.5 * 0.125) + R.col(2) * (239.5 * 0.125);
    EXPECT_LT((p.image.block<3, 1>(0, 3) - centre).norm(), 1e-2) << "mm";
    if (i > 0) {
      EXPECT_NEAR(p.t_image - pairs[i - 1].t_image, 0.1, 0.011) << "the image period";
    }
  }
}
