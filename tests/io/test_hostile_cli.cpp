// The command-line tool on hostile files and option values (docs/safety.md,
// "Hostile inputs: files and command line"): each refused fast, in bounded
// memory (1 GB of address space), with exit code 2 for a bad command line or
// 1 for a bad input file, and one printable line on stderr naming the file.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "sonospine/io/metaio.hpp"
#include "sonospine/io/volume_file.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using sonospine::io::testing::ScratchDir;
using sonospine::io::testing::readBytes;
using sonospine::io::testing::writeBytes;
using sonospine::io::testing::writeText;

namespace {

struct AppRun {
  int code = -1;
  std::string out, err;
  double seconds = 0.0;
};

std::string slurp(const fs::path& f) {
  std::ifstream in(f, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// `sonospine ARGS...` with at most 1 GB of address space and 60 s.
AppRun runApp(const ScratchDir& dir, const std::vector<std::string>& args) {
  std::string cmd = "timeout 60 prlimit --as=1000000000 '" + std::string(SONOSPINE_APP) + "'";
  for (const auto& a : args) cmd += " '" + a + "'";
  cmd += " < /dev/null > '" + (dir / "stdout").string() + "' 2> '" + (dir / "stderr").string() + "'";
  const auto t0 = std::chrono::steady_clock::now();
  const int status = std::system(cmd.c_str());
  AppRun r;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = slurp(dir / "stdout");
  r.err = slurp(dir / "stderr");
  return r;
}

/// One line of printable ASCII ending in a newline.
bool oneLine(const std::string& s) {
  if (s.empty() || s.back() != '\n') return false;
  for (std::size_t i = 0; i + 1 < s.size(); ++i) {
    const auto c = static_cast<unsigned char>(s[i]);
    if (c < 0x20 || c >= 0x7f) return false;
  }
  return true;
}

/// Refused with `code`, fast, with `text` in one printable line on stderr.
void expectRefused(const AppRun& r, int code, const std::string& text) {
  EXPECT_EQ(r.code, code) << r.err;
  EXPECT_LT(r.seconds, 20.0);
  EXPECT_NE(r.err.find(text), std::string::npos) << r.err;
  // CLI11 adds a hint line ("AppRun with --help ...") to usage errors; the error itself is the first line.
  const std::string first = r.err.substr(0, r.err.find('\n') + 1);
  EXPECT_TRUE(oneLine(first)) << r.err;
}

std::string frameFields(int k, const std::string& transform) {
  char label[32];
  std::snprintf(label, sizeof label, "Seq_Frame%04d_", k);
  const std::string l = label;
  return l + "ProbeToTrackerTransform = " + transform + "\n" + l + "ProbeToTrackerTransformStatus = OK\n" + l +
         "Timestamp = " + std::to_string(k) + "\n" + l + "ImageStatus = OK\n";
}

void writeSequence(const fs::path& p, const std::string& dims, const std::string& extra, const std::string& frames,
                   const std::vector<std::uint8_t>& data) {
  const std::string h = "ObjectType = Image\nNDims = 3\nBinaryData = True\nDimSize = " + dims +
                        "\nElementType = MET_UCHAR\n" + extra + frames + "ElementDataFile = LOCAL\n";
  std::vector<std::uint8_t> bytes(h.begin(), h.end());
  bytes.insert(bytes.end(), data.begin(), data.end());
  writeBytes(p, bytes.data(), bytes.size());
}

const std::string kIdentity = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1";

/// A small valid sequence: 2 frames of 40 x 30, 1 mm apart.
void writeSmallSequence(const fs::path& p) {
  writeSequence(p, "40 30 2", "", frameFields(0, kIdentity) + frameFields(1, "1 0 0 0 0 1 0 1 0 0 1 0 0 0 0 1"),
                std::vector<std::uint8_t>(2400, 100));
}

void writeNrrd(const fs::path& p, const std::string& sizes, const std::string& extra, std::size_t bytes) {
  writeText(p, "NRRD0004\ntype: uint8\ndimension: 3\nsizes: " + sizes + "\n" + extra + "encoding: raw\n\n" +
                   std::string(bytes, '\1'));
}

}  // namespace

TEST(HostileCli, CharacterDevicesAreRefusedAsInputs) {
  ScratchDir dir;
  fs::create_symlink("/dev/zero", dir / "zero.seq.mha");
  fs::create_directories(dir / "demos");
  fs::create_symlink("/dev/zero", dir / "demos" / "demo_1.csv");
  expectRefused(runApp(dir, {"reconstruct", "/dev/zero", "--out", (dir / "v.nrrd").string()}), 2,
                "/dev/zero: is a character device, expected a regular file");
  expectRefused(runApp(dir, {"reconstruct", (dir / "zero.seq.mha").string(), "--out", (dir / "v.nrrd").string()}), 2,
                "character device");
  expectRefused(runApp(dir, {"measure", "/dev/zero", "--out", (dir / "c.png").string()}), 2, "character device");
  expectRefused(runApp(dir, {"scan", "--subject-file", "/dev/zero", "--out", (dir / "scan").string()}), 2,
                "character device");
  expectRefused(runApp(dir, {"scan", "--impedance", "/dev/zero", "--out", (dir / "scan").string()}), 2,
                "character device");
  expectRefused(runApp(dir, {"demos", "--subject-file", "/dev/zero", "--out", (dir / "d").string()}), 2,
                "character device");
  expectRefused(runApp(dir, {"learn", (dir / "demos").string(), "--out", (dir / "imp.json").string()}), 1,
                "demo_1.csv: is a character device");
  EXPECT_FALSE(fs::exists(dir / "scan"));
}

TEST(HostileCli, FoldersAreNotSubjectFiles) {
  ScratchDir dir;
  expectRefused(runApp(dir, {"subjects", "--subject-file", dir.path().string()}), 2, "is a folder");
  expectRefused(runApp(dir, {"synth-us", "--subject-file", dir.path().string(), "--out", (dir / "s").string()}), 2,
                "is a folder");
  EXPECT_FALSE(fs::exists(dir / "s"));
}

TEST(HostileCli, SequencesDeclaringMoreThanTheyHoldAreRefusedInBoundedMemory) {
  ScratchDir dir;
  // 1 KB header declaring one 65536 x 65536 frame, no pixel data.
  writeSequence(dir / "huge.seq.mha", "65536 65536 1", "", frameFields(0, kIdentity), {});
  expectRefused(runApp(dir, {"reconstruct", (dir / "huge.seq.mha").string(), "--out", (dir / "v.nrrd").string()}), 1,
                "huge.seq.mha: DimSize: declares frames of 65536 x 65536 pixels = 4294967296 bytes, more than the cap");
  // The same frame zlib-compressed from 64 MB of zeros (a zlib bomb).
  const std::vector<std::uint8_t> zeros(std::size_t{64} << 20, 0);
  const std::vector<std::uint8_t> z = sonospine::io::compressBytes(zeros.data(), zeros.size(), false);
  writeSequence(dir / "bomb.seq.mha", "65536 65536 1", "CompressedData = True\nCompressedDataSize = " + std::to_string(z.size()) + "\n",
                frameFields(0, kIdentity), z);
  expectRefused(runApp(dir, {"reconstruct", (dir / "bomb.seq.mha").string(), "--out", (dir / "v.nrrd").string()}), 1,
                "more than the cap");
  // 40 frames of 640 x 480 (12 MB) under the default cap, over a cap of 4 MiB.
  std::string fields;
  for (int k = 0; k < 40; ++k) fields += frameFields(k, kIdentity);
  writeSequence(dir / "many.seq.mha", "640 480 40", "CompressedData = True\n", fields, z);
  expectRefused(runApp(dir, {"reconstruct", (dir / "many.seq.mha").string(), "--out", (dir / "v.nrrd").string(),
                                "--max-input-mb", "4"}),
                1, "frame 13 takes the pixel data read past the cap of 4194304 bytes");
  EXPECT_FALSE(fs::exists(dir / "v.nrrd"));
}

TEST(HostileCli, FramesFarApartAreRefusedWithTheSizeAndTheCap) {
  ScratchDir dir;
  // Two 40 x 30 frames of 10 mm pixels, 500 mm apart along every axis: a 6 KB file asking for gigabytes.
  writeSequence(dir / "far.seq.mha", "40 30 2", "ImageToProbeTransform = 10 0 0 0 0 0 10 0 0 10 0 0 0 0 0 1\n",
                frameFields(0, kIdentity) + frameFields(1, "1 0 0 500 0 1 0 500 0 0 1 500 0 0 0 1"),
                std::vector<std::uint8_t>(2400, 100));
  const AppRun r = runApp(dir, {"reconstruct", (dir / "far.seq.mha").string(), "--out", (dir / "v.nrrd").string()});
  expectRefused(r, 1, "MB, more than the cap of 2048 MB");
  EXPECT_NE(r.err.find("--spacing, --max-volume-mb"), std::string::npos) << r.err;
  // A coarser spacing fits.
  EXPECT_EQ(runApp(dir, {"reconstruct", (dir / "far.seq.mha").string(), "--out", (dir / "v.nrrd").string(), "--spacing",
                            "10"})
                .code,
            0);
}

TEST(HostileCli, ABadZlibChecksumFails) {
  ScratchDir dir;
  std::vector<std::uint8_t> px(2400, 100);
  std::vector<std::uint8_t> z = sonospine::io::compressBytes(px.data(), px.size(), false);
  z.back() ^= 0x5a;
  writeSequence(dir / "bad.seq.mha", "40 30 2", "CompressedData = True\n",
                frameFields(0, kIdentity) + frameFields(1, "1 0 0 0 0 1 0 1 0 0 1 0 0 0 0 1"), z);
  for (const bool strict : {false, true}) {
    std::vector<std::string> args = {"reconstruct", (dir / "bad.seq.mha").string(), "--out", (dir / "v.nrrd").string()};
    if (strict) args.push_back("--strict");
    expectRefused(runApp(dir, args), 1, "incorrect data check");
  }
}

TEST(HostileCli, AnOutputNeverReplacesItsInput) {
  ScratchDir dir;
  writeSmallSequence(dir / "rec.seq.mha");
  const std::vector<std::uint8_t> before = readBytes(dir / "rec.seq.mha");
  fs::create_hard_link(dir / "rec.seq.mha", dir / "hard.mha");
  fs::create_symlink(dir / "rec.seq.mha", dir / "soft.mha");
  for (const char* out : {"rec.seq.mha", "hard.mha", "soft.mha"}) {
    expectRefused(runApp(dir, {"reconstruct", (dir / "rec.seq.mha").string(), "--out", (dir / out).string()}), 2,
                  "the output would replace the input");
  }
  expectRefused(runApp(dir, {"reconstruct", (dir / "rec.seq.mha").string(), "--out", (dir / "." / "rec.seq.mha").string()}),
                2, "would replace");
  EXPECT_EQ(readBytes(dir / "rec.seq.mha"), before);

  ASSERT_EQ(runApp(dir, {"reconstruct", (dir / "rec.seq.mha").string(), "--out", (dir / "v.nrrd").string()}).code, 0);
  const std::vector<std::uint8_t> volume = readBytes(dir / "v.nrrd");
  expectRefused(runApp(dir, {"measure", (dir / "v.nrrd").string(), "--out", (dir / "c.png").string(), "--json",
                                (dir / "v.nrrd").string()}),
                2, "would replace the input");
  EXPECT_EQ(readBytes(dir / "v.nrrd"), volume);

  fs::create_directories(dir / "demos");
  writeText(dir / "demos" / "demo_1.csv", "t,px,py,vx,vy,wx,wy,wz,rx,ry,rz,fz\n0,0,0,0,0,0,0,0,0,0,0,0\n1,0,0,0,0,0,0,0,0,0,0,0\n");
  const std::string demo = slurp(dir / "demos" / "demo_1.csv");
  expectRefused(runApp(dir, {"learn", (dir / "demos").string(), "--out", (dir / "demos" / "demo_1.csv").string()}), 2,
                "would replace the input");
  EXPECT_EQ(slurp(dir / "demos" / "demo_1.csv"), demo);
}

TEST(HostileCli, VolumesAndTheirImagesAreBounded) {
  ScratchDir dir;
  writeNrrd(dir / "line.nrrd", "1 1048576 1", "", 1048576);
  expectRefused(runApp(dir, {"measure", (dir / "line.nrrd").string(), "--out", (dir / "c.png").string()}), 1,
                "line.nrrd: sizes: expected sizes from 1 to 16384, got 1 1048576 1");
  writeNrrd(dir / "thin.nrrd", "1 16384 1", "", 16384);
  expectRefused(runApp(dir, {"measure", (dir / "thin.nrrd").string(), "--out", (dir / "c.png").string()}), 1,
                "the coronal image of this volume");
  writeNrrd(dir / "nan.nrrd", "4 4 4", "spacings: 1 nan 1\n", 64);
  expectRefused(runApp(dir, {"measure", (dir / "nan.nrrd").string(), "--out", (dir / "c.png").string()}), 1, "nan.nrrd");
  writeNrrd(dir / "inf.nrrd", "4 4 4", "space origin: (inf,0,0)\n", 64);
  expectRefused(runApp(dir, {"measure", (dir / "inf.nrrd").string(), "--out", (dir / "c.png").string()}), 1, "origin");
  for (const char* hs : {"1e30", "-5"}) {
    writeText(dir / "v.mhd", std::string("ObjectType = Image\nNDims = 3\nDimSize = 4 4 4\nElementType = MET_UCHAR\nHeaderSize = ") + hs +
                                 "\nElementDataFile = v.raw\n");
    writeText(dir / "v.raw", std::string(64, '\1'));
    expectRefused(runApp(dir, {"measure", (dir / "v.mhd").string(), "--out", (dir / "c.png").string()}), 1,
                  "HeaderSize: expected -1 or a whole number of bytes");
  }
  EXPECT_FALSE(fs::exists(dir / "c.png"));
}

TEST(HostileCli, HugePngsAreRefusedBeforeDecoding) {
  ScratchDir dir;
  // A PNG signature and an IHDR chunk of 30000 x 30000 grey pixels: the header alone.
  const unsigned char png[] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n', 0, 0, 0, 13, 'I', 'H', 'D', 'R',
                               0, 0, 0x75, 0x30, 0, 0, 0x75, 0x30, 8, 0, 0, 0, 0, 0, 0, 0, 0};
  writeBytes(dir / "huge.png", png, sizeof png);
  expectRefused(runApp(dir, {"detect", (dir / "huge.png").string(), "--detector", "classical"}), 1,
                "huge.png: the PNG is 30000 x 30000 pixels, expected 1 to 4096 pixels a side");
  writeText(dir / "text.png", "not an image");
  expectRefused(runApp(dir, {"detect", (dir / "text.png").string(), "--detector", "classical"}), 1, "not a PNG file");
}

TEST(HostileCli, NanAndOutOfRangeOptionsAreUsageErrors) {
  ScratchDir dir;
  const std::string out = (dir / "scan").string();
  for (const std::vector<std::string>& bad : std::vector<std::vector<std::string>>{
           {"--force", "nan"},
           {"--force", "inf"},
           {"--speed", "nan"},
           {"--seed", "-1"},
           {"--sweep-seconds", "-5"},
           {"--sweep-seconds", "nan"},
           {"--weights", "0,0,0,0"},
           {"--weights", "nan,1,1,1"},
           {"--weights", "1,-1,1,1"}}) {
    std::vector<std::string> args = {"scan", "--out", out};
    args.insert(args.end(), bad.begin(), bad.end());
    const AppRun r = runApp(dir, args);
    EXPECT_EQ(r.code, 2) << bad[0] << " " << bad[1] << ": " << r.err;
    EXPECT_NE(r.err.find(bad[0]), std::string::npos) << r.err;
  }
  EXPECT_FALSE(fs::exists(dir / "scan"));
  fs::create_directories(dir / "demos");
  for (const std::vector<std::string>& bad : std::vector<std::vector<std::string>>{
           {"--bic-samples", "inf"}, {"--bic-samples", "nan"}, {"--seed", "-1"}, {"--seed", "1.5"}}) {
    std::vector<std::string> args = {"learn", (dir / "demos").string(), "--out", (dir / "imp.json").string()};
    args.insert(args.end(), bad.begin(), bad.end());
    EXPECT_EQ(runApp(dir, args).code, 2) << bad[0] << " " << bad[1];
  }
  writeSmallSequence(dir / "rec.seq.mha");
  for (const char* spacing : {"nan", "inf", "0", "-1"})
    EXPECT_EQ(runApp(dir, {"reconstruct", (dir / "rec.seq.mha").string(), "--out", (dir / "v.nrrd").string(), "--spacing",
                              spacing})
                  .code,
              2)
        << spacing;
  EXPECT_EQ(runApp(dir, {"synth-us", "--subject", "subject-1", "--seed", "-1", "--out", (dir / "s").string()}).code, 2);
  EXPECT_EQ(runApp(dir, {"demos", "--seed", "-1", "--out", (dir / "d").string()}).code, 2);
  EXPECT_EQ(runApp(dir, {"model", "--q", "nan,0,0,0,0,0"}).code, 2);
}

TEST(HostileCli, MalformedInputFilesExitWithOneAndPrintableMessages) {
  ScratchDir dir;
  // Raw bytes and a newline in a sequence header value.
  writeText(dir / "raw.seq.mha", "ObjectType = Image\nNDims = 3\nDimSize = 4 3 1\nElementType = \x1b[2J\xff\r\nElementDataFile = LOCAL\n");
  const AppRun r = runApp(dir, {"reconstruct", (dir / "raw.seq.mha").string(), "--out", (dir / "v.nrrd").string()});
  expectRefused(r, 1, "raw.seq.mha: ElementType: expected MET_UCHAR");
  EXPECT_NE(r.err.find("\\x1b[2J\\xff"), std::string::npos) << r.err;
  // Malformed demonstration CSV, subject YAML, volume: all 1.
  fs::create_directories(dir / "demos");
  writeText(dir / "demos" / "demo_1.csv", "t,px\n0,0\n");
  expectRefused(runApp(dir, {"learn", (dir / "demos").string(), "--out", (dir / "imp.json").string()}), 1, "demo_1.csv");
  writeText(dir / "s.yaml", "name: [unclosed\n");
  expectRefused(runApp(dir, {"subjects", "--subject-file", (dir / "s.yaml").string()}), 1, "s.yaml");
  writeText(dir / "v.nrrd", "NRRD0004\ntype: float\n\n");
  expectRefused(runApp(dir, {"measure", (dir / "v.nrrd").string(), "--out", (dir / "c.png").string()}), 1, "v.nrrd: type");
}

TEST(HostileCli, AnUnwritableOutputIsBlamedOnTheOutput) {
  if (::geteuid() == 0) GTEST_SKIP() << "root writes into read-only folders";
  ScratchDir dir;
  writeSmallSequence(dir / "rec.seq.mha");
  ASSERT_EQ(runApp(dir, {"reconstruct", (dir / "rec.seq.mha").string(), "--out", (dir / "v.nrrd").string()}).code, 0);
  fs::create_directories(dir / "ro");
  fs::permissions(dir / "ro", fs::perms::owner_read | fs::perms::owner_exec);
  const AppRun r = runApp(dir, {"measure", (dir / "v.nrrd").string(), "--out", (dir / "ro" / "c.png").string()});
  fs::permissions(dir / "ro", fs::perms::owner_all);
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(oneLine(r.err)) << r.err;
  EXPECT_NE(r.err.find("c.png: cannot write the output"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("v.nrrd"), std::string::npos) << r.err;
}

TEST(HostileCli, QpRefusesACharacterDeviceOnStdin) {
  ScratchDir dir;
  const std::string cmd = "timeout 60 prlimit --as=1000000000 '" + std::string(SONOSPINE_APP) + "' qp < /dev/zero > /dev/null 2> '" +
                          (dir / "stderr").string() + "'";
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 2);
  const std::string err = slurp(dir / "stderr");
  EXPECT_NE(err.find("stdin: a character device"), std::string::npos) << err;
  EXPECT_TRUE(oneLine(err)) << err;
}

TEST(HostileCli, ReconstructWithAPlusConfiguration) {
  ScratchDir dir;
  const fs::path data = fs::path(SONOSPINE_SOURCE_DIR) / "tests/data/plus";
  const std::string seq = (data / "BoneUltrasound_L14.igs.mha").string(), cfg = (data / "BoneUltrasound_L14_config.xml").string();
  const AppRun ok = runApp(dir, {"reconstruct", seq, "--plus-config", cfg, "--out", (dir / "v.mha").string()});
  ASSERT_EQ(ok.code, 0) << ok.err;
  for (const char* text : {"\"used\": 21", "\"transform\": \"ImageToReference\"", "\"interpolation\": \"LINEAR\"", "\"filled_share\""})
    EXPECT_NE(ok.out.find(text), std::string::npos) << text << "\n" << ok.out;
  EXPECT_TRUE(fs::exists(dir / "v.mha"));
  // The configuration sets the reconstruction: the options that would contradict it are refused.
  expectRefused(runApp(dir, {"reconstruct", seq, "--plus-config", cfg, "--spacing", "1", "--out", (dir / "w.mha").string()}), 2,
                "--plus-config excludes --spacing");
  // A configuration without the calibration: the missing link is named.
  writeText(dir / "nocal.xml", "<PlusConfiguration><VolumeReconstruction OutputSpacing=\"1 1 1\"/></PlusConfiguration>");
  expectRefused(runApp(dir, {"reconstruct", seq, "--plus-config", (dir / "nocal.xml").string(), "--out", (dir / "x.mha").string()}), 1,
                "no chain of transforms from Image to Reference");
  writeText(dir / "bad.xml", "<PlusConfiguration>\n<VolumeReconstruction OutputSpacing=\"1 x 1\"/>\n</PlusConfiguration>");
  expectRefused(runApp(dir, {"reconstruct", seq, "--plus-config", (dir / "bad.xml").string(), "--out", (dir / "y.mha").string()}), 1,
                "bad.xml: line 2: <VolumeReconstruction> OutputSpacing: expected 3 finite numbers, got 'x'");
  expectRefused(runApp(dir, {"reconstruct", seq, "--plus-config", "/dev/zero", "--out", (dir / "z.mha").string()}), 2,
                "character device");
}
