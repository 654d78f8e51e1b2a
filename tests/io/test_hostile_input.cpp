// Hostile inputs to the io readers (docs/safety.md, "Hostile inputs"): devices,
// folders and FIFOs, headers that declare more than the file holds, zlib bombs
// and bad checksums, non-finite geometry, raw bytes in messages.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <string>
#include <vector>

#include "sonospine/io/input_file.hpp"
#include "sonospine/io/metaio.hpp"
#include "sonospine/io/sequence_file.hpp"
#include "sonospine/io/volume_file.hpp"
#include "test_util.hpp"

using namespace sonospine::io;
using sonospine::io::testing::ScratchDir;
using sonospine::io::testing::writeBytes;
using sonospine::io::testing::writeText;

namespace {

/// The message of the FileError `fn` throws ("" when it throws none).
template <typename Fn>
std::string errorOf(Fn&& fn) {
  try {
    fn();
  } catch (const FileError& e) {
    return e.what();
  }
  return "";
}

bool printableLine(const std::string& s) {
  for (unsigned char c : s)
    if (c < 0x20 || c >= 0x7f) return false;
  return true;
}

/// A sequence header; `extra` (global and frame fields) goes before ElementDataFile.
std::string sequenceHeader(const std::string& dims, const std::string& extra = "") {
  return "ObjectType = Image\nNDims = 3\nBinaryData = True\nDimSize = " + dims +
         "\nElementType = MET_UCHAR\n" + extra + "ElementDataFile = LOCAL\n";
}

std::string frameFields(int k, double y_mm) {
  char label[32];
  std::snprintf(label, sizeof label, "Seq_Frame%04d_", k);
  const std::string l = label;
  return l + "ProbeToTrackerTransform = 1 0 0 0 0 1 0 " + std::to_string(y_mm) + " 0 0 1 0 0 0 0 1\n" + l +
         "ProbeToTrackerTransformStatus = OK\n" + l + "Timestamp = " + std::to_string(k) + "\n" + l + "ImageStatus = OK\n";
}

void writeFile(const std::filesystem::path& p, const std::string& header, const std::vector<std::uint8_t>& data) {
  std::vector<std::uint8_t> bytes(header.begin(), header.end());
  bytes.insert(bytes.end(), data.begin(), data.end());
  writeBytes(p, bytes.data(), bytes.size());
}

}  // namespace

TEST(HostileInput, NonRegularFilesAreRefusedBeforeReading) {
  ScratchDir dir;
  EXPECT_NE(errorOf([] { checkInputFile("/dev/zero"); }).find("/dev/zero: is a character device, expected a regular file"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { checkInputFile(dir.path()); }).find("is a folder"), std::string::npos);
  EXPECT_NE(errorOf([&] { checkInputFile(dir / "missing"); }).find("no such file"), std::string::npos);
  ASSERT_EQ(::mkfifo((dir / "fifo").c_str(), 0600), 0);
  EXPECT_NE(errorOf([&] { checkInputFile(dir / "fifo"); }).find("is a FIFO"), std::string::npos);
  // Through a symbolic link with the reader's extension: the target counts.
  std::filesystem::create_symlink("/dev/zero", dir / "zero.seq.mha");
  std::filesystem::create_symlink("/dev/zero", dir / "zero.nrrd");
  std::filesystem::create_symlink("/dev/zero", dir / "zero.mha");
  EXPECT_NE(errorOf([&] { readSequenceFile(dir / "zero.seq.mha"); }).find("character device"), std::string::npos);
  EXPECT_NE(errorOf([&] { readVolume(dir / "zero.nrrd"); }).find("character device"), std::string::npos);
  EXPECT_NE(errorOf([&] { readVolume(dir / "zero.mha"); }).find("character device"), std::string::npos);
  EXPECT_NE(errorOf([&] { compressSequenceFile(dir / "zero.seq.mha"); }).find("character device"), std::string::npos);
  // A detached data file that is a device.
  writeText(dir / "dev.seq.mhd", "ObjectType = Image\nNDims = 3\nDimSize = 4 3 2\nElementType = MET_UCHAR\nElementDataFile = /dev/zero\n");
  EXPECT_NE(errorOf([&] { readSequenceFile(dir / "dev.seq.mhd"); }).find("character device"), std::string::npos);
  // A size cap.
  writeText(dir / "text", std::string(100, 'a'));
  EXPECT_NE(errorOf([&] { readInputText(dir / "text", 99); }).find("100 bytes, more than the 99"), std::string::npos);
  EXPECT_EQ(readInputText(dir / "text", 100).size(), 100u);
}

TEST(HostileInput, AHeaderWithoutLineBreaksIsRefused) {
  ScratchDir dir;
  writeText(dir / "long.seq.mha", "ObjectType = Image\nComment = " + std::string(kMaxMetaLineChars + 10, 'x'));
  EXPECT_NE(errorOf([&] { readSequenceFile(dir / "long.seq.mha"); }).find("longer than 1048576 characters"), std::string::npos);
  writeText(dir / "long.nrrd", "NRRD0004\ntype: " + std::string(kMaxMetaLineChars + 10, 'x'));
  EXPECT_NE(errorOf([&] { readVolume(dir / "long.nrrd"); }).find("longer than"), std::string::npos);
}

TEST(HostileInput, DeclaredFramesBeyondTheDataAllocateNothing) {
  ScratchDir dir;
  // 1 KB header declaring 65536 x 65536: the frame is refused before it is allocated.
  writeFile(dir / "huge.seq.mha", sequenceHeader("65536 65536 1", frameFields(0, 0.0)), {});
  EXPECT_NE(errorOf([&] { readSequenceFile(dir / "huge.seq.mha"); })
                .find("65536 x 65536 pixels = 4294967296 bytes, more than the cap of 2147483648 bytes"),
            std::string::npos);
  // Under the cap but with no pixel data: truncated, no frame, nothing allocated.
  writeFile(dir / "big.seq.mha", sequenceHeader("16384 16384 1", frameFields(0, 0.0)), std::vector<std::uint8_t>(100));
  const SequenceReadResult r = readSequenceFile(dir / "big.seq.mha");
  EXPECT_TRUE(r.truncated);
  EXPECT_TRUE(r.frames.empty());
  SequenceReadOptions strict;
  strict.allow_truncated = false;
  EXPECT_NE(errorOf([&] { readSequenceFile(dir / "big.seq.mha", strict); }).find("the file ends inside the pixel data"),
            std::string::npos);
  // The cap is an option.
  SequenceReadOptions small;
  small.max_pixel_bytes = 1000;
  writeFile(dir / "two.seq.mha", sequenceHeader("40 30 2", frameFields(0, 0.0) + frameFields(1, 1.0)),
            std::vector<std::uint8_t>(2400, 9));
  EXPECT_EQ(readSequenceFile(dir / "two.seq.mha").frames.size(), 2u);
  EXPECT_NE(errorOf([&] { readSequenceFile(dir / "two.seq.mha", small); }).find("1200 bytes, more than the cap of 1000 bytes"),
            std::string::npos);
  small.max_pixel_bytes = 2000;  // one frame fits, two do not
  EXPECT_NE(errorOf([&] { readSequenceFile(dir / "two.seq.mha", small); }).find("frame 1 takes the pixel data read past the cap of 2000"),
            std::string::npos);
  // A corrupt frame count is still recovered from as a truncation (the frames present are read).
  writeFile(dir / "count.seq.mha", sequenceHeader("40 30 99999999999", frameFields(0, 0.0) + frameFields(1, 1.0)),
            std::vector<std::uint8_t>(2400, 9));
  const SequenceReadResult c = readSequenceFile(dir / "count.seq.mha");
  EXPECT_TRUE(c.truncated);
  EXPECT_EQ(c.frames.size(), 2u);
}

TEST(HostileInput, CompressedFramesBeyondWhatTheDataCanInflateToAllocateNothing) {
  ScratchDir dir;
  // 2 frames of 2048 x 1024 declared, 1 KB of compressed data: 1 KB inflates to at most 1 MB.
  const std::vector<std::uint8_t> zeros(1000, 0);
  const std::vector<std::uint8_t> z = compressBytes(zeros.data(), zeros.size(), false);
  writeFile(dir / "bomb.seq.mha",
            sequenceHeader("2048 1024 2", "CompressedData = True\nCompressedDataSize = " + std::to_string(z.size()) + "\n" +
                                              frameFields(0, 0.0) + frameFields(1, 1.0)),
            z);
  const SequenceReadResult r = readSequenceFile(dir / "bomb.seq.mha");
  EXPECT_TRUE(r.truncated);
  EXPECT_TRUE(r.frames.empty());
  ASSERT_FALSE(r.warnings.empty());
  EXPECT_NE(r.warnings.back().find("cannot hold the next frame"), std::string::npos) << r.warnings.back();
}

TEST(HostileInput, ABadZlibChecksumIsAnError) {
  ScratchDir dir;
  std::vector<std::uint8_t> px(2 * 12);
  for (std::size_t i = 0; i < px.size(); ++i) px[i] = static_cast<std::uint8_t>(3 * i + 1);
  std::vector<std::uint8_t> z = compressBytes(px.data(), px.size(), false);
  const std::string header = sequenceHeader("4 3 2", "CompressedData = True\nCompressedDataSize = " + std::to_string(z.size()) +
                                                         "\n" + frameFields(0, 0.0) + frameFields(1, 1.0));
  writeFile(dir / "good.seq.mha", header, z);
  EXPECT_EQ(readSequenceFile(dir / "good.seq.mha").frames.size(), 2u);
  z.back() ^= 0x5a;  // the last byte of the Adler-32
  writeFile(dir / "bad.seq.mha", header, z);
  EXPECT_NE(errorOf([&] { readSequenceFile(dir / "bad.seq.mha"); }).find("incorrect data check"), std::string::npos);
  SequenceReadOptions strict;
  strict.allow_truncated = false;
  EXPECT_NE(errorOf([&] { readSequenceFile(dir / "bad.seq.mha", strict); }).find("incorrect data check"), std::string::npos);
  // More data in the stream than the header declares.
  const std::string one = sequenceHeader("4 3 1", "CompressedData = True\n" + frameFields(0, 0.0));
  writeFile(dir / "more.seq.mha", one, compressBytes(px.data(), px.size(), false));
  EXPECT_NE(errorOf([&] { readSequenceFile(dir / "more.seq.mha"); }).find("more bytes than the header declares"),
            std::string::npos);

  // Volumes: MetaImage zlib and NRRD gzip.
  sonospine::imaging::Volume v;
  v.size = {4, 3, 2};
  v.voxels = px;
  writeVolume(dir / "v.mha", v, {.compress = true});
  writeVolume(dir / "v.nrrd", v, {.compress = true});
  EXPECT_EQ(readVolume(dir / "v.mha").voxels, px);
  EXPECT_EQ(readVolume(dir / "v.nrrd").voxels, px);
  for (const char* name : {"v.mha", "v.nrrd"}) {
    std::vector<std::uint8_t> b = sonospine::io::testing::readBytes(dir / name);
    b[b.size() - (std::string(name) == "v.nrrd" ? 8 : 1)] ^= 0x5a;  // zlib: Adler-32; gzip: CRC-32
    writeBytes(dir / name, b.data(), b.size());
    EXPECT_NE(errorOf([&] { readVolume(dir / name); }).find("incorrect data check"), std::string::npos) << name;
  }
}

TEST(HostileInput, VolumeSizesAndGeometryAreBounded) {
  ScratchDir dir;
  const auto nrrd = [&](const std::string& sizes, const std::string& geometry) {
    writeText(dir / "v.nrrd", "NRRD0004\ntype: uint8\ndimension: 3\nsizes: " + sizes + "\n" + geometry + "encoding: raw\n\n" +
                                  std::string(64, '\1'));
    return errorOf([&] { readVolume(dir / "v.nrrd"); });
  };
  EXPECT_NE(nrrd("1 1048576 1", "").find("expected sizes from 1 to 16384, got 1 1048576 1"), std::string::npos);
  EXPECT_NE(nrrd("16384 16384 16", "").find("more than the cap of 2147483648"), std::string::npos);
  EXPECT_EQ(nrrd("4 4 4", ""), "");
  EXPECT_NE(nrrd("4 4 4", "spacings: nan 1 1\n").find("spacing"), std::string::npos);
  EXPECT_NE(nrrd("4 4 4", "spacings: inf 1 1\n").find("spacing"), std::string::npos);
  EXPECT_NE(nrrd("4 4 4", "space origin: (nan,0,0)\n").find("origin"), std::string::npos);
  EXPECT_NE(nrrd("4 4 4", "space directions: (1,0,0) (1,0,0) (0,0,1)\n").find("directions"), std::string::npos);

  const auto mha = [&](const std::string& fields) {
    writeText(dir / "v.mhd", "ObjectType = Image\nNDims = 3\nDimSize = 4 4 4\nElementType = MET_UCHAR\n" + fields +
                                 "ElementDataFile = v.raw\n");
    writeText(dir / "v.raw", std::string(64 + 16, '\1'));
    return errorOf([&] { readVolume(dir / "v.mhd"); });
  };
  EXPECT_EQ(mha("HeaderSize = 16\n"), "");
  EXPECT_EQ(mha("HeaderSize = -1\n"), "");
  EXPECT_NE(mha("HeaderSize = 1e30\n").find("HeaderSize: expected -1 or a whole number of bytes from 0 to the data file's 80"),
            std::string::npos);
  EXPECT_NE(mha("HeaderSize = -5\n").find("HeaderSize"), std::string::npos);
  EXPECT_NE(mha("HeaderSize = nan\n").find("HeaderSize"), std::string::npos);
  EXPECT_NE(mha("ElementSpacing = 1 nan 1\n").find("ElementSpacing"), std::string::npos);
  EXPECT_NE(mha("ElementSpacing = 1 inf 1\n").find("spacing"), std::string::npos);
  EXPECT_NE(mha("Offset = 0 0 inf\n").find("origin"), std::string::npos);
  EXPECT_NE(mha("TransformMatrix = 1 0 0 0 nan 0 0 0 1\n").find("directions"), std::string::npos);
}

TEST(HostileInput, ErrorMessagesArePrintableOneLiners) {
  ScratchDir dir;
  writeText(dir / "raw.seq.mha", std::string("ObjectType = Image\nNDims = 3\nDimSize = 4 3 1\nElementType = MET_\x01\x1b[31m\xff\n") +
                                     "ElementDataFile = LOCAL\n");
  const std::string e = errorOf([&] { readSequenceFile(dir / "raw.seq.mha"); });
  ASSERT_FALSE(e.empty());
  EXPECT_TRUE(printableLine(e)) << e;
  EXPECT_NE(e.find("MET_\\x01\\x1b[31m"), std::string::npos) << e;
  writeText(dir / "nl.seq.mha", "ObjectType = Image\nbad line \x02\xfe with no equals sign\nElementDataFile = LOCAL\n");
  const std::string e2 = errorOf([&] { readSequenceFile(dir / "nl.seq.mha"); });
  EXPECT_TRUE(printableLine(e2)) << e2;
  EXPECT_NE(e2.find("line 2"), std::string::npos) << e2;
  EXPECT_EQ(printable("a\nb\r\t\x7f", 80), "a\\nb\\r\\t\\x7f");
  EXPECT_EQ(printable(std::string(100, 'z'), 10), "zzzzzzzzzz...");
}
