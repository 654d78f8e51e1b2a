// PLUS sequence metafile: round trips, PLUS-style files, crash safety, bad input.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>
#include <zlib.h>

#include <cmath>
#include <random>
#include <string>

#include <Eigen/Geometry>

#include "sonospine/io/metaio.hpp"
#include "sonospine/imaging/volume_reconstructor.hpp"
#include "sonospine/io/sequence_file.hpp"
#include "test_util.hpp"

using sonospine::imaging::Image8;
using sonospine::imaging::TrackedFrame;
using namespace sonospine::io;
using sonospine::io::testing::ScratchDir;
using sonospine::io::testing::readBytes;
using sonospine::io::testing::writeBytes;
using sonospine::io::testing::writeText;

namespace {

TrackedFrame makeFrame(std::size_t k, int w = 640, int h = 480) {
  TrackedFrame f;
  f.image = Image8(w, h);
  std::uint32_t s = static_cast<std::uint32_t>(k) * 2654435761u + 12345u;
  for (auto& p : f.image.pixels) {
    s = s * 1664525u + 1013904223u;
    p = static_cast<std::uint8_t>(s >> 24);
  }
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = Eigen::AngleAxisd(0.01 * static_cast<double>(k) + 0.1, Eigen::Vector3d(0.2, 0.3, 1).normalized())
                            .toRotationMatrix();
  m.block<3, 1>(0, 3) = Eigen::Vector3d(1.5, 0.25 * static_cast<double>(k) + 1.0 / 3.0, 100.0 / 7.0);
  f.probe_to_tracker = m;
  f.timestamp_s = 12.5 + static_cast<double>(k) / 30.0;
  f.fields["ContactForce"] = formatNumber(10.0 + 0.01 * static_cast<double>(k));
  return f;
}

void expectSameFrame(const TrackedFrame& a, const TrackedFrame& b) {
  EXPECT_EQ(a.image, b.image);
  EXPECT_EQ(a.probe_to_tracker, b.probe_to_tracker);  // bit-exact through the text
  EXPECT_EQ(a.timestamp_s, b.timestamp_s);
  EXPECT_EQ(a.transform_ok, b.transform_ok);
  EXPECT_EQ(a.image_ok, b.image_ok);
  EXPECT_EQ(a.fields, b.fields);
}

std::size_t dataOffset(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return static_cast<std::size_t>(readMetaHeader(p, in).data_offset);
}

// A hand-made file as PLUS writes it: global fields in PLUS's order, then the
// frame fields, ElementDataFile last. 3 frames of 4 x 3 pixels.
std::string plusHeader(const std::string& dimsize, const std::string& data_file, const std::string& extra = "",
                       bool frame1_transform = true) {
  std::string h =
      "ObjectType = Image\n"
      "NDims = 3\n"
      "AnatomicalOrientation = RAI\n"
      "BinaryData = True\n"
      "BinaryDataByteOrderMSB = False\n"
      "CenterOfRotation = 0 0 0\n" +
      extra +
      "DimSize = " + dimsize + "\n"
      "ElementNumberOfChannels = 1\n"
      "ElementSpacing = 1 1 1\n"
      "ElementType = MET_UCHAR\n"
      "Kinds = domain domain list\n"
      "Offset = 0 0 0\n"
      "TransformMatrix = 1 0 0 0 1 0 0 0 1\n"
      "UltrasoundImageOrientation = MF\n"
      "UltrasoundImageType = BRIGHTNESS\n"
      // Frame 2 before frame 0: PLUS readers accept fields in any order.
      "Seq_Frame0002_ProbeToTrackerTransform = 1 0 0 10 0 1 0 22 0 0 1 30 0 0 0 1\n"
      "Seq_Frame0002_ProbeToTrackerTransformStatus = OK\n"
      "Seq_Frame0002_Timestamp = 0.2\n"
      "Seq_Frame0002_ImageStatus = OK\n"
      "Seq_Frame0000_FrameNumber = 0\n"
      "Seq_Frame0000_ImageStatus = OK\n"
      "Seq_Frame0000_ProbeToTrackerTransform = 0 -1 0 10 1 0 0 20 0 0 1 30 0 0 0 1\n"
      "Seq_Frame0000_ProbeToTrackerTransformStatus = OK\n"
      "Seq_Frame0000_Timestamp = 0\n";
  if (frame1_transform) h += "Seq_Frame0001_ProbeToTrackerTransform = 1 0 0 10 0 1 0 21 0 0 1 30 0 0 0 1\n";
  h +=
      "Seq_Frame0001_ProbeToTrackerTransformStatus = OK\n"
      "Seq_Frame0001_Timestamp = 0.1\n"
      "Seq_Frame0001_ImageStatus = OK\n"
      "ElementDataFile = " + data_file + "\n";
  return h;
}

std::vector<std::uint8_t> plusPixels() {
  std::vector<std::uint8_t> px(3 * 12);
  for (std::size_t i = 0; i < px.size(); ++i) px[i] = static_cast<std::uint8_t>(i * 7 + 1);
  return px;
}

void checkPlusFrames(const SequenceReadResult& r) {
  ASSERT_EQ(r.width, 4);
  ASSERT_EQ(r.height, 3);
  ASSERT_EQ(r.frames_declared, 3u);
  ASSERT_EQ(r.frames.size(), 3u);
  EXPECT_FALSE(r.truncated);
  const std::vector<std::uint8_t> px = plusPixels();
  for (std::size_t k = 0; k < 3; ++k) {
    EXPECT_EQ(r.frames[k].image.pixels, std::vector<std::uint8_t>(px.begin() + 12 * k, px.begin() + 12 * (k + 1)));
    EXPECT_DOUBLE_EQ(r.frames[k].timestamp_s, 0.1 * static_cast<double>(k));
    EXPECT_DOUBLE_EQ(r.frames[k].probe_to_tracker(1, 3), 20.0 + static_cast<double>(k));
  }
  EXPECT_DOUBLE_EQ(r.frames[0].probe_to_tracker(0, 1), -1.0);
  EXPECT_DOUBLE_EQ(r.frames[0].probe_to_tracker(1, 0), 1.0);
  EXPECT_EQ(r.frames[0].fields.at("FrameNumber"), "0");
  EXPECT_EQ(r.global_fields.at("AnatomicalOrientation"), "RAI");
}

}  // namespace

TEST(SequenceFile, RoundTripIsBitExact) {
  ScratchDir dir;
  const auto path = dir / "scan.seq.mha";
  std::vector<TrackedFrame> frames;
  for (std::size_t k = 0; k < 5; ++k) frames.push_back(makeFrame(k));
  frames[2].transform_ok = false;
  frames[3].image_ok = false;
  {
    SequenceFileWriter w(path);
    for (const auto& f : frames) w.append(f);
    EXPECT_EQ(w.frameCount(), 5u);
  }
  SequenceReadOptions keep;
  keep.keep_unusable_frames = true;
  const SequenceReadResult all = readSequenceFile(path, keep);
  ASSERT_EQ(all.frames.size(), 5u);
  for (std::size_t k = 0; k < 5; ++k) expectSameFrame(all.frames[k], frames[k]);
  ASSERT_TRUE(all.image_to_probe.has_value());
  EXPECT_EQ(*all.image_to_probe, sonospine::imaging::defaultImageToProbe());

  const SequenceReadResult usable = readSequenceFile(path);
  ASSERT_EQ(usable.frames.size(), 3u);
  EXPECT_EQ(usable.skipped_transform, 1u);
  EXPECT_EQ(usable.skipped_image, 1u);
  expectSameFrame(usable.frames[2], frames[4]);
  EXPECT_FALSE(usable.truncated);
  EXPECT_TRUE(usable.warnings.empty());
}

TEST(SequenceFile, HeaderHasThePlusLayout) {
  ScratchDir dir;
  const auto path = dir / "scan.seq.mha";
  {
    SequenceFileWriter w(path);
    w.append(makeFrame(0));
    w.append(makeFrame(1));
  }
  const std::vector<std::uint8_t> bytes = readBytes(path);
  const std::string text(bytes.begin(), bytes.end());
  EXPECT_EQ(text.rfind("ObjectType = Image\nNDims = 3\n", 0), 0u);
  const std::size_t off = dataOffset(path);
  EXPECT_EQ(bytes.size() - off, 2u * 640u * 480u);
  EXPECT_EQ(text.substr(off - 24, 24), "ElementDataFile = LOCAL\n");
  const std::vector<std::string> ordered = {
      "BinaryData = True\n",       "BinaryDataByteOrderMSB = False\n", "CompressedData = False\n",
      "DimSize = 640 480 2",       "ElementSpacing = 1 1 1\n",          "Kinds = domain domain list\n",
      "ElementType = MET_UCHAR\n", "UltrasoundImageOrientation = MF\n", "UltrasoundImageType = BRIGHTNESS\n",
      "Seq_Frame0000_ProbeToTrackerTransform = ", "Seq_Frame0000_ProbeToTrackerTransformStatus = OK\n",
      "Seq_Frame0000_Timestamp = 12.5\n", "Seq_Frame0000_ImageStatus = OK\n", "Seq_Frame0000_ContactForce = 10\n",
      "Seq_Frame0001_ProbeToTrackerTransform = "};
  std::size_t pos = 0;
  for (const std::string& s : ordered) {
    const std::size_t p = text.find(s, pos);
    ASSERT_NE(p, std::string::npos) << "missing or out of order: " << s;
    EXPECT_LT(p, off);
    pos = p;
  }
}

TEST(SequenceFile, RegrowsTheHeaderWhenSlotsRunOut) {
  ScratchDir dir;
  const auto path = dir / "scan.seq.mha";
  SequenceWriterOptions opt;
  opt.width = 32;
  opt.height = 16;
  opt.initial_capacity = 2;
  opt.slot_bytes = 1024;
  std::vector<TrackedFrame> frames;
  {
    SequenceFileWriter w(path, opt);
    for (std::size_t k = 0; k < 7; ++k) {
      frames.push_back(makeFrame(k, 32, 16));
      w.append(frames.back());
      // Valid after every append, including right after a regrow.
      EXPECT_EQ(readSequenceFile(path).frames.size(), k + 1);
    }
    EXPECT_EQ(w.capacity(), 8u);
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "scan.seq.mha.tmp"));
  const SequenceReadResult r = readSequenceFile(path);
  ASSERT_EQ(r.frames.size(), 7u);
  for (std::size_t k = 0; k < 7; ++k) expectSameFrame(r.frames[k], frames[k]);
}

TEST(SequenceFile, ReadsAHandMadePlusFile) {
  ScratchDir dir;
  const auto path = dir / "plus.seq.mha";
  const std::string h = plusHeader("4 3 3", "LOCAL");
  std::vector<std::uint8_t> bytes(h.begin(), h.end());
  const std::vector<std::uint8_t> px = plusPixels();
  bytes.insert(bytes.end(), px.begin(), px.end());
  writeBytes(path, bytes.data(), bytes.size());
  checkPlusFrames(readSequenceFile(path));
}

TEST(SequenceFile, ReadsMhdWithRawFile) {
  ScratchDir dir;
  writeText(dir / "plus.seq.mhd", plusHeader("4 3 3", "plus.raw"));
  const std::vector<std::uint8_t> px = plusPixels();
  writeBytes(dir / "plus.raw", px.data(), px.size());
  checkPlusFrames(readSequenceFile(dir / "plus.seq.mhd"));
}

TEST(SequenceFile, ReadsZlibCompressedData) {
  ScratchDir dir;
  const std::vector<std::uint8_t> px = plusPixels();
  const std::vector<std::uint8_t> z = compressBytes(px.data(), px.size(), false);
  {
    const std::string h = plusHeader("4 3 3", "LOCAL", "CompressedData = True\nCompressedDataSize = " + std::to_string(z.size()) + "\n");
    std::vector<std::uint8_t> bytes(h.begin(), h.end());
    bytes.insert(bytes.end(), z.begin(), z.end());
    writeBytes(dir / "z.seq.mha", bytes.data(), bytes.size());
    checkPlusFrames(readSequenceFile(dir / "z.seq.mha"));
    // Truncated compressed data: the frames inflated before the cut survive.
    std::vector<std::uint8_t> cut(bytes.begin(), bytes.end() - static_cast<std::ptrdiff_t>(z.size() / 2));
    writeBytes(dir / "zcut.seq.mha", cut.data(), cut.size());
    const SequenceReadResult r = readSequenceFile(dir / "zcut.seq.mha");
    EXPECT_TRUE(r.truncated);
    EXPECT_LT(r.frames.size(), 3u);
    for (std::size_t k = 0; k < r.frames.size(); ++k)
      EXPECT_EQ(r.frames[k].image.pixels, std::vector<std::uint8_t>(px.begin() + 12 * k, px.begin() + 12 * (k + 1)));
  }
  // .mhd + compressed raw file.
  writeText(dir / "z.seq.mhd", plusHeader("4 3 3", "z.zraw", "CompressedData = True\n"));
  writeBytes(dir / "z.zraw", z.data(), z.size());
  checkPlusFrames(readSequenceFile(dir / "z.seq.mhd"));
}

TEST(SequenceFile, FlipsOtherOrientationsToMF) {
  ScratchDir dir;
  std::string h = plusHeader("4 3 3", "LOCAL");
  h.replace(h.find("UltrasoundImageOrientation = MF"), 31, "UltrasoundImageOrientation = UN");
  std::vector<std::uint8_t> bytes(h.begin(), h.end());
  const std::vector<std::uint8_t> px = plusPixels();
  bytes.insert(bytes.end(), px.begin(), px.end());
  writeBytes(dir / "un.seq.mha", bytes.data(), bytes.size());
  const SequenceReadResult r = readSequenceFile(dir / "un.seq.mha");
  ASSERT_EQ(r.frames.size(), 3u);
  // UN: columns and rows both reversed relative to MF.
  for (int row = 0; row < 3; ++row)
    for (int col = 0; col < 4; ++col)
      EXPECT_EQ(r.frames[0].image.at(col, row), px[static_cast<std::size_t>((2 - row) * 4 + (3 - col))]);
}

TEST(SequenceFile, ThreeLetterOrientationsOfPlusReadAsTheirFirstTwo) {
  ScratchDir dir;
  const std::vector<std::uint8_t> px = plusPixels();
  const auto withOrientation = [&](const std::string& o) {
    std::string h = plusHeader("4 3 3", "LOCAL");
    h.replace(h.find("UltrasoundImageOrientation = MF"), 31, "UltrasoundImageOrientation = " + o);
    std::vector<std::uint8_t> bytes(h.begin(), h.end());
    bytes.insert(bytes.end(), px.begin(), px.end());
    const std::filesystem::path file = dir / (o + ".seq.mha");
    writeBytes(file, bytes.data(), bytes.size());
    return file;
  };
  const SequenceReadResult un = readSequenceFile(withOrientation("UN"));
  for (const std::string o : {"UNA", "UND", "UNN"}) {
    const SequenceReadResult r = readSequenceFile(withOrientation(o));
    ASSERT_EQ(r.frames.size(), 3u) << o;
    EXPECT_EQ(r.frames[1].image.pixels, un.frames[1].image.pixels) << o;
  }
  for (const std::string o : {"MFX", "MFAA", "AMF"}) {
    try {
      (void)readSequenceFile(withOrientation(o));
      ADD_FAILURE() << o << " was accepted";
    } catch (const sonospine::io::FileError& e) {
      EXPECT_NE(std::string(e.what()).find("UltrasoundImageOrientation"), std::string::npos) << e.what();
    }
  }
}

// A recording written by PLUS itself (tests/data/plus/README.md).
TEST(SequenceFile, ReadsARecordingWrittenByPlus) {
  const std::filesystem::path file = std::filesystem::path(SONOSPINE_SOURCE_DIR) / "tests/data/plus/NwirePhantomFreehand.igs.mha";
  const SequenceReadResult r = readSequenceFile(file);
  ASSERT_EQ(r.frames.size(), 97u);
  EXPECT_FALSE(r.truncated);
  EXPECT_EQ(r.frames[0].image.width, 820);
  EXPECT_EQ(r.frames[0].image.height, 616);
  // Frame 0's ProbeToTracker translation as the file writes it (mm): -190.886 -98.0911 -1949.07.
  EXPECT_NEAR(r.frames[0].probe_to_tracker(0, 3), -190.886, 1e-3);
  EXPECT_NEAR(r.frames[0].probe_to_tracker(2, 3), -1949.07, 1e-2);
}

TEST(SequenceFile, StreamsFramesAndReadsPosesWithoutPixels) {
  // PLUS's compressed N-wire recording: frame by frame to a callback, and the
  // fields alone, give what the whole read gives; a grid from poses alone is the grid.
  const std::filesystem::path file = std::filesystem::path(SONOSPINE_SOURCE_DIR) / "tests/data/plus/NwirePhantomFreehand.igs.mha";
  const SequenceReadResult all = readSequenceFile(file);
  SequenceReadOptions stream;
  std::size_t n = 0;
  stream.on_frame = [&](const TrackedFrame& f) {
    ASSERT_LT(n, all.frames.size());
    EXPECT_EQ(f.image, all.frames[n].image);
    EXPECT_EQ(f.probe_to_tracker, all.frames[n].probe_to_tracker);
    EXPECT_EQ(f.timestamp_s, all.frames[n].timestamp_s);
    ++n;
  };
  stream.max_pixel_bytes = 820 * 616;  // one frame: streaming holds no more
  const SequenceReadResult streamed = readSequenceFile(file, stream);
  EXPECT_EQ(n, all.frames.size());
  EXPECT_TRUE(streamed.frames.empty());
  SequenceReadOptions fields;
  fields.read_pixels = false;
  const SequenceReadResult poses = readSequenceFile(file, fields);
  ASSERT_EQ(poses.frames.size(), all.frames.size());
  for (std::size_t k = 0; k < poses.frames.size(); ++k) {
    EXPECT_TRUE(poses.frames[k].image.pixels.empty());
    EXPECT_EQ(poses.frames[k].image.width, 820);
    EXPECT_EQ(poses.frames[k].probe_to_tracker, all.frames[k].probe_to_tracker);
  }
  sonospine::imaging::ReconstructionConfig c;
  c.spacing_mm = 1.0;
  const auto a = sonospine::imaging::volumeGeometryFromFrames(all.frames, c);
  const auto b = sonospine::imaging::volumeGeometryFromFrames(poses.frames, c);
  EXPECT_EQ(a.size, b.size);
  EXPECT_EQ(a.origin_mm, b.origin_mm);
  EXPECT_EQ(a.directions, b.directions);
}

TEST(SequenceFileCrashSafety, TruncationAtEveryByteKeepsTheCompleteFrames) {
  ScratchDir dir;
  const auto path = dir / "scan.seq.mha";
  SequenceWriterOptions opt;
  opt.width = 16;
  opt.height = 8;
  opt.initial_capacity = 4;
  opt.slot_bytes = 512;
  std::vector<TrackedFrame> frames;
  {
    SequenceFileWriter w(path, opt);
    for (std::size_t k = 0; k < 5; ++k) {  // 5 > 4: one regrow
      frames.push_back(makeFrame(k, 16, 8));
      w.append(frames.back());
    }
  }
  const std::vector<std::uint8_t> full = readBytes(path);
  const std::size_t off = dataOffset(path);
  const std::size_t fb = 16 * 8;
  ASSERT_EQ(full.size(), off + 5 * fb);
  const auto cut = dir / "cut.seq.mha";
  // Every byte from the end of the header on; a stride of 7 through the rest of the header.
  for (std::size_t n = 0; n <= full.size(); n += (n + 64 < off ? 7 : 1)) {
    writeBytes(cut, full.data(), n);
    if (n < off) {
      // No pixel of any frame precedes the cut: a clear error (or, when only
      // the final newline of the header is cut, no frame), never a crash.
      try {
        const SequenceReadResult r = readSequenceFile(cut);
        EXPECT_EQ(n, off - 1);
        EXPECT_TRUE(r.frames.empty());
        EXPECT_TRUE(r.truncated);
      } catch (const FileError& e) {
        EXPECT_EQ(e.field(), "ElementDataFile") << e.what();
      }
      continue;
    }
    const std::size_t expect = std::min<std::size_t>(5, (n - off) / fb);
    SequenceReadResult r;
    ASSERT_NO_THROW(r = readSequenceFile(cut)) << "cut at " << n;
    ASSERT_EQ(r.frames.size(), expect) << "cut at " << n;
    EXPECT_EQ(r.truncated, expect < 5);
    for (std::size_t k = 0; k < expect; ++k) expectSameFrame(r.frames[k], frames[k]);
    if (expect < 5) {
      SequenceReadOptions strict;
      strict.allow_truncated = false;
      EXPECT_THROW(readSequenceFile(cut, strict), FileError);
    }
  }
}

TEST(SequenceFileCrashSafety, KilledWriterLeavesEveryAcknowledgedFrame) {
  ScratchDir dir;
  for (int round = 0; round < 4; ++round) {
    const auto path = dir / ("kill" + std::to_string(round) + ".seq.mha");
    int pipefd[2];
    ASSERT_EQ(::pipe(pipefd), 0);
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      ::close(pipefd[0]);
      try {
        SequenceWriterOptions opt;
        opt.initial_capacity = 4;  // regrows happen while the parent may kill
        SequenceFileWriter w(path, opt);
        for (std::size_t k = 0; k < 400; ++k) {
          w.append(makeFrame(k));
          const char ack = 1;
          if (::write(pipefd[1], &ack, 1) != 1) ::_exit(3);
        }
      } catch (...) {
        ::_exit(2);
      }
      ::_exit(0);
    }
    ::close(pipefd[1]);
    const int wanted = 2 + round * 7;
    int acks = 0;
    char c;
    while (acks < wanted && ::read(pipefd[0], &c, 1) == 1) ++acks;
    ::kill(pid, SIGKILL);  // most likely in the middle of the next append
    int status = 0;
    ::waitpid(pid, &status, 0);
    while (::read(pipefd[0], &c, 1) == 1) ++acks;  // acks sent before the kill landed
    ::close(pipefd[0]);
    ASSERT_EQ(acks >= wanted, true) << "child died early, status " << status;
    SequenceReadResult r;
    ASSERT_NO_THROW(r = readSequenceFile(path));
    EXPECT_GE(r.frames.size(), static_cast<std::size_t>(acks));
    EXPECT_LE(r.frames.size(), static_cast<std::size_t>(acks) + 1);
    for (std::size_t k = 0; k < r.frames.size(); ++k) expectSameFrame(r.frames[k], makeFrame(k));
  }
}

TEST(SequenceFileBadInput, ClearErrors) {
  ScratchDir dir;
  const std::vector<std::uint8_t> px = plusPixels();
  const auto make = [&](const std::string& name, const std::string& header, std::size_t npx) {
    std::vector<std::uint8_t> bytes(header.begin(), header.end());
    bytes.insert(bytes.end(), px.begin(), px.begin() + static_cast<std::ptrdiff_t>(npx));
    writeBytes(dir / name, bytes.data(), bytes.size());
    return dir / name;
  };
  const auto expectError = [](const std::filesystem::path& p, const std::string& field, const std::string& what) {
    try {
      readSequenceFile(p);
      ADD_FAILURE() << p << ": no error";
    } catch (const FileError& e) {
      EXPECT_EQ(e.field(), field) << e.what();
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(p.string()), std::string::npos) << e.what();
    }
  };
  expectError(make("dim2.mha", plusHeader("4 3", "LOCAL"), 36), "DimSize", "expected 3 numbers");
  expectError(make("dimx.mha", plusHeader("4 x 3", "LOCAL"), 36), "DimSize", "expected a number");
  expectError(make("dim0.mha", plusHeader("0 3 3", "LOCAL"), 36), "DimSize", "frame size");
  expectError(make("notrans.mha", plusHeader("4 3 3", "LOCAL", "", false), 36),
              "Seq_Frame0001_ProbeToTrackerTransform", "missing");
  std::string h15 = plusHeader("4 3 3", "LOCAL");
  h15.replace(h15.find("1 0 0 10 0 1 0 22 0 0 1 30 0 0 0 1"), 34, "1 0 0 10 0 1 0 22 0 0 1 30 0 0 0");
  expectError(make("t15.mha", h15, 36), "Seq_Frame0002_ProbeToTrackerTransform", "expected 16 numbers");
  std::string hs = plusHeader("4 3 3", "LOCAL");
  hs.replace(hs.find("MET_UCHAR"), 9, "MET_SHORT");
  expectError(make("short.mha", hs, 36), "ElementType", "MET_UCHAR");
  expectError(make("raw_missing.mhd", plusHeader("4 3 3", "nothere.raw"), 0), "ElementDataFile", "does not exist");
  expectError(make("noheader.mha", "ObjectType = Image\nNDims = 3\nDimSize = 4 3 3\n", 0), "ElementDataFile",
              "without 'ElementDataFile'");
  expectError(make("garbage.mha", "\x01\x02garbage without equals\n", 0), "line 1", "expected 'Key = Value'");
  writeText(dir / "empty.mha", "");
  expectError(dir / "empty.mha", "ElementDataFile", "truncated");
  EXPECT_THROW(readSequenceFile(dir / "does-not-exist.mha"), FileError);

  // DimSize larger than the data: the complete frames are recovered, with a warning.
  const auto shortp = make("short_data.mha", plusHeader("4 3 3", "LOCAL"), 30);
  const SequenceReadResult r = readSequenceFile(shortp);
  EXPECT_TRUE(r.truncated);
  EXPECT_EQ(r.frames.size(), 2u);
  ASSERT_EQ(r.warnings.size(), 1u);
  EXPECT_NE(r.warnings[0].find("only 2 are complete"), std::string::npos) << r.warnings[0];
  SequenceReadOptions strict;
  strict.allow_truncated = false;
  EXPECT_THROW(readSequenceFile(shortp, strict), FileError);

  // An absurd frame count allocates nothing up front: the data decides.
  const SequenceReadResult huge = readSequenceFile(make("huge.mha", plusHeader("4 3 99999999999", "LOCAL"), 36));
  EXPECT_TRUE(huge.truncated);
  EXPECT_EQ(huge.frames.size(), 3u);
}

TEST(SequenceFileBadInput, NonOkFramesAreSkippedAndCounted) {
  ScratchDir dir;
  std::string h = plusHeader("4 3 3", "LOCAL");
  h.replace(h.find("Seq_Frame0001_ProbeToTrackerTransformStatus = OK"), 48,
            "Seq_Frame0001_ProbeToTrackerTransformStatus = INVALID");
  h.replace(h.find("Seq_Frame0002_ImageStatus = OK"), 30, "Seq_Frame0002_ImageStatus = INVALID");
  std::vector<std::uint8_t> bytes(h.begin(), h.end());
  const std::vector<std::uint8_t> px = plusPixels();
  bytes.insert(bytes.end(), px.begin(), px.end());
  writeBytes(dir / "status.mha", bytes.data(), bytes.size());
  const SequenceReadResult r = readSequenceFile(dir / "status.mha");
  ASSERT_EQ(r.frames.size(), 1u);
  EXPECT_EQ(r.skipped_transform, 1u);
  EXPECT_EQ(r.skipped_image, 1u);
  EXPECT_EQ(r.skipped(), 2u);
  EXPECT_EQ(r.frames[0].image.pixels, std::vector<std::uint8_t>(px.begin(), px.begin() + 12));
}

TEST(SequenceFileBadInput, CorruptedHeadersNeverCrash) {
  ScratchDir dir;
  const auto path = dir / "ok.seq.mha";
  SequenceWriterOptions opt;
  opt.width = 8;
  opt.height = 4;
  opt.initial_capacity = 3;
  opt.slot_bytes = 512;
  {
    SequenceFileWriter w(path, opt);
    for (std::size_t k = 0; k < 3; ++k) w.append(makeFrame(k, 8, 4));
  }
  const std::vector<std::uint8_t> good = readBytes(path);
  const std::size_t off = dataOffset(path);
  std::mt19937 rng(7);
  const auto bad = dir / "bad.seq.mha";
  const std::string junk = "= \n0123456789.-eE xX";
  for (int trial = 0; trial < 300; ++trial) {
    std::vector<std::uint8_t> b = good;
    const int edits = 1 + static_cast<int>(rng() % 4);
    for (int e = 0; e < edits; ++e) b[rng() % off] = static_cast<std::uint8_t>(junk[rng() % junk.size()]);
    writeBytes(bad, b.data(), b.size());
    try {
      const SequenceReadResult r = readSequenceFile(bad);
      EXPECT_LE(r.frames.size(), 3u);
    } catch (const FileError&) {
      // a clear error is fine
    }
  }
}

TEST(SequenceFileWriterErrors, RejectsBadFrames) {
  ScratchDir dir;
  SequenceWriterOptions opt;
  opt.width = 8;
  opt.height = 4;
  opt.slot_bytes = 512;
  SequenceFileWriter w(dir / "w.seq.mha", opt);
  EXPECT_THROW(w.append(makeFrame(0, 9, 4)), FileError);
  TrackedFrame f = makeFrame(0, 8, 4);
  f.fields["Bad Name"] = "1";
  EXPECT_THROW(w.append(f), FileError);
  f.fields.clear();
  f.fields["Timestamp"] = "1";
  EXPECT_THROW(w.append(f), FileError);
  f.fields.clear();
  f.fields["Long"] = std::string(600, 'x');
  EXPECT_THROW(w.append(f), FileError);  // does not fit a 512-byte slot
  f.fields.clear();
  f.probe_to_tracker(0, 3) = std::nan("");
  w.append(f);  // a non-finite pose is recorded as INVALID
  EXPECT_EQ(w.frameCount(), 1u);
  w.close();
  EXPECT_THROW(w.append(makeFrame(1, 8, 4)), FileError);
  SequenceReadOptions keep;
  keep.keep_unusable_frames = true;
  const SequenceReadResult r = readSequenceFile(dir / "w.seq.mha", keep);
  ASSERT_EQ(r.frames.size(), 1u);
  EXPECT_FALSE(r.frames[0].transform_ok);
  EXPECT_EQ(r.skipped_transform, 1u);
  EXPECT_THROW(SequenceFileWriter(dir / "x.mha", [] {
                 SequenceWriterOptions o;
                 o.slot_bytes = 1000;
                 return o;
               }()),
               FileError);
}

TEST(SequenceCompression, CompressedFileReadsBackBitExactAndIsPlusLayout) {
  ScratchDir dir;
  const auto path = dir / "scan.seq.mha";
  std::vector<TrackedFrame> frames;
  for (std::size_t k = 0; k < 6; ++k) {
    TrackedFrame f = makeFrame(k);
    // Speckle-free stripes compress well; keep one noisy frame.
    if (k != 3)
      for (int y = 0; y < f.image.height; ++y)
        for (int x = 0; x < f.image.width; ++x)
          f.image.pixels[static_cast<std::size_t>(y * f.image.width + x)] = static_cast<std::uint8_t>((x / 8 + y / 4 + k) % 256);
    frames.push_back(std::move(f));
  }
  frames[1].image_ok = false;
  SequenceWriterOptions opt;
  opt.global_fields["SourceName"] = "test";
  {
    SequenceFileWriter w(path, opt);
    for (const auto& f : frames) w.append(f);
  }
  SequenceReadOptions keep;
  keep.keep_unusable_frames = true;
  const SequenceReadResult before = readSequenceFile(path, keep);
  const std::uint64_t data_start = dataOffset(path);

  const SequenceCompression c = compressSequenceFile(path);
  EXPECT_EQ(c.frames, 6u);
  EXPECT_EQ(c.bytes_before, data_start + 6u * 640u * 480u);
  EXPECT_EQ(c.bytes_after, std::filesystem::file_size(path));
  EXPECT_LT(c.bytes_after, c.bytes_before / 2);
  EXPECT_FALSE(std::filesystem::exists(dir / "scan.seq.mha.tmp"));

  const SequenceReadResult after = readSequenceFile(path, keep);
  ASSERT_EQ(after.frames.size(), 6u);
  for (std::size_t k = 0; k < 6; ++k) expectSameFrame(after.frames[k], frames[k]);
  EXPECT_EQ(after.image_to_probe, before.image_to_probe);
  EXPECT_EQ(after.global_fields.at("SourceName"), "test");
  EXPECT_FALSE(after.truncated);

  // The header as PLUS writes compressed sequences; the payload inflates with
  // zlib's own uncompress() to the frames' pixels in order.
  const std::vector<std::uint8_t> bytes = readBytes(path);
  const std::string text(bytes.begin(), bytes.end());
  const std::size_t data_line = text.find("ElementDataFile = LOCAL\n");
  ASSERT_NE(data_line, std::string::npos);
  const std::string header = text.substr(0, data_line);
  EXPECT_EQ(header.find("SonospinePadding"), std::string::npos);
  EXPECT_NE(header.find("CompressedData = True\n"), std::string::npos);
  EXPECT_EQ(header.find("CompressedData = False"), std::string::npos);
  EXPECT_NE(header.find("DimSize = 640 480 6\n"), std::string::npos);
  const std::size_t size_at = header.find("CompressedDataSize = ");
  ASSERT_NE(size_at, std::string::npos);
  const std::size_t payload_at = data_line + std::string("ElementDataFile = LOCAL\n").size();
  EXPECT_EQ(std::stoull(header.substr(size_at + 21)), bytes.size() - payload_at);
  std::vector<std::uint8_t> raw(6u * 640u * 480u);
  uLongf raw_size = static_cast<uLongf>(raw.size());
  ASSERT_EQ(uncompress(raw.data(), &raw_size, bytes.data() + payload_at, static_cast<uLong>(bytes.size() - payload_at)), Z_OK);
  ASSERT_EQ(raw_size, raw.size());
  for (std::size_t k = 0; k < 6; ++k)
    EXPECT_TRUE(std::equal(frames[k].image.pixels.begin(), frames[k].image.pixels.end(), raw.begin() + static_cast<std::ptrdiff_t>(k * 640u * 480u)));
}

TEST(SequenceCompression, AHandMadePlusFileCompressesToo) {
  ScratchDir dir;
  const std::string h = plusHeader("4 3 3", "LOCAL");
  std::vector<std::uint8_t> bytes(h.begin(), h.end());
  const std::vector<std::uint8_t> px = plusPixels();
  bytes.insert(bytes.end(), px.begin(), px.end());
  writeBytes(dir / "p.seq.mha", bytes.data(), bytes.size());
  compressSequenceFile(dir / "p.seq.mha", 9);
  checkPlusFrames(readSequenceFile(dir / "p.seq.mha"));
}

TEST(SequenceCompression, RefusesWhatItCannotCompressAndLeavesTheFile) {
  ScratchDir dir;
  const std::vector<std::uint8_t> px = plusPixels();
  const auto expectRefused = [&](const std::filesystem::path& p, const std::string& says) {
    const std::vector<std::uint8_t> original = readBytes(p);
    try {
      compressSequenceFile(p);
      ADD_FAILURE() << p << " was compressed";
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << e.what();
    }
    EXPECT_EQ(readBytes(p), original) << p << " changed";
    EXPECT_FALSE(std::filesystem::exists(p.string() + ".tmp"));
  };
  {  // already compressed
    const std::vector<std::uint8_t> z = compressBytes(px.data(), px.size(), false);
    const std::string h = plusHeader("4 3 3", "LOCAL", "CompressedData = True\nCompressedDataSize = " + std::to_string(z.size()) + "\n");
    std::vector<std::uint8_t> bytes(h.begin(), h.end());
    bytes.insert(bytes.end(), z.begin(), z.end());
    writeBytes(dir / "z.seq.mha", bytes.data(), bytes.size());
    expectRefused(dir / "z.seq.mha", "already compressed");
  }
  {  // pixel data shorter than DimSize
    const std::string h = plusHeader("4 3 3", "LOCAL");
    std::vector<std::uint8_t> bytes(h.begin(), h.end());
    bytes.insert(bytes.end(), px.begin(), px.end() - 5);
    writeBytes(dir / "cut.seq.mha", bytes.data(), bytes.size());
    expectRefused(dir / "cut.seq.mha", "truncated");
  }
  {  // pixel data in another file
    writeText(dir / "x.seq.mhd", plusHeader("4 3 3", "x.raw"));
    writeBytes(dir / "x.raw", px.data(), px.size());
    expectRefused(dir / "x.seq.mhd", "expected LOCAL");
  }
  {  // no header end
    writeText(dir / "h.seq.mha", "ObjectType = Image\nNDims = 3\n");
    expectRefused(dir / "h.seq.mha", "ElementDataFile");
  }
}
