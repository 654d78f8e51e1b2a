// NRRD and MetaImage volumes: bit-exact round trips, headers, bad input.
#include <gtest/gtest.h>

#include <random>
#include <string>

#include <Eigen/Geometry>

#include "sonospine/io/metaio.hpp"
#include "sonospine/io/volume_file.hpp"
#include "test_util.hpp"

using sonospine::imaging::Volume;
using namespace sonospine::io;
using sonospine::io::testing::ScratchDir;
using sonospine::io::testing::readBytes;
using sonospine::io::testing::writeBytes;
using sonospine::io::testing::writeText;

namespace {

Volume makeVolume(bool rotated) {
  Volume v;
  v.size = {13, 7, 5};
  v.spacing_mm = Eigen::Vector3d(0.5, 0.5, 0.75);
  v.origin_mm = Eigen::Vector3d(-12.25, 3.1, 100.0 / 3.0);
  if (rotated) v.directions = Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  v.voxels.resize(v.voxelCount());
  std::mt19937 rng(3);
  for (auto& x : v.voxels) x = static_cast<std::uint8_t>(rng());
  return v;
}

void expectSameVolume(const Volume& a, const Volume& b, double geom_tol) {
  EXPECT_EQ(a.size, b.size);
  EXPECT_EQ(a.voxels, b.voxels);
  EXPECT_TRUE(a.spacing_mm.isApprox(b.spacing_mm, geom_tol)) << a.spacing_mm.transpose() << " vs " << b.spacing_mm.transpose();
  EXPECT_LE((a.origin_mm - b.origin_mm).norm(), geom_tol);
  EXPECT_LE((a.directions - b.directions).norm(), geom_tol);
}

std::string headerOf(const std::filesystem::path& p) {
  const std::vector<std::uint8_t> b = readBytes(p);
  std::string s(b.begin(), b.end());
  const auto end = s.find("\n\n");
  return end == std::string::npos ? s : s.substr(0, end + 1);
}

}  // namespace

TEST(VolumeFile, NrrdRoundTripIsBitExact) {
  ScratchDir dir;
  for (bool gz : {false, true}) {
    const Volume v = makeVolume(false);
    const auto p = dir / (gz ? "v_gz.nrrd" : "v.nrrd");
    writeNrrd(p, v, {.compress = gz});
    const Volume r = readNrrd(p);
    EXPECT_EQ(r, v);  // axis-aligned geometry is exact too
    const std::string h = headerOf(p);
    for (const char* field : {"NRRD0004\n", "type: uint8\n", "dimension: 3\n", "space: left-posterior-superior\n",
                              "sizes: 13 7 5\n", "space directions: (0.5,0,0) (0,0.5,0) (0,0,0.75)\n",
                              "space origin: (-12.25,3.1,33.333333333333336)\n"})
      EXPECT_NE(h.find(field), std::string::npos) << field << " not in\n" << h;
    EXPECT_NE(h.find(gz ? "encoding: gzip\n" : "encoding: raw\n"), std::string::npos);
    EXPECT_FALSE(std::filesystem::exists(dir / (gz ? "v_gz.nrrd.tmp" : "v.nrrd.tmp")));
  }
  const Volume rot = makeVolume(true);
  writeVolume(dir / "rot.nrrd", rot);
  expectSameVolume(readVolume(dir / "rot.nrrd"), rot, 1e-12);
}

TEST(VolumeFile, MetaImageRoundTripIsBitExact) {
  ScratchDir dir;
  for (bool z : {false, true}) {
    for (const char* name : {"v.mha", "v.mhd"}) {
      const Volume v = makeVolume(false);
      const auto p = dir / (std::string(z ? "z" : "") + name);
      writeMetaImage(p, v, {.compress = z});
      EXPECT_EQ(readMetaImage(p), v) << p;
    }
  }
  EXPECT_TRUE(std::filesystem::exists(dir / "v.raw"));
  EXPECT_TRUE(std::filesystem::exists(dir / "zv.zraw"));
  const Volume rot = makeVolume(true);
  writeVolume(dir / "rot.mha", rot);
  EXPECT_EQ(readVolume(dir / "rot.mha"), rot);  // TransformMatrix is written as-is: exact
  const std::string h = headerOf(dir / "rot.mha");
  EXPECT_EQ(h.rfind("ObjectType = Image\nNDims = 3\n", 0), 0u);
  // TransformMatrix lists axis 0's direction first (as ITK writes it).
  const std::string tm = "TransformMatrix = " + formatNumber(rot.directions(0, 0)) + " " + formatNumber(rot.directions(1, 0));
  EXPECT_NE(h.find(tm), std::string::npos) << h;
}

TEST(VolumeFile, ReadsRasNrrdAsLps) {
  ScratchDir dir;
  const std::string h =
      "NRRD0005\n# made by hand\ntype: unsigned char\ndimension: 3\nspace: right-anterior-superior\nsizes: 2 2 1\n"
      "space directions: (-0.5,0,0) (0,-0.5,0) (0,0,2)\nkinds: domain domain domain\nencoding: raw\n"
      "space origin: (10,20,30)\nmy key:=my value\n\n";
  std::vector<std::uint8_t> b(h.begin(), h.end());
  for (std::uint8_t x : {1, 2, 3, 4}) b.push_back(x);
  writeBytes(dir / "ras.nrrd", b.data(), b.size());
  const Volume v = readNrrd(dir / "ras.nrrd");
  EXPECT_EQ(v.size, (std::array<int, 3>{2, 2, 1}));
  EXPECT_EQ(v.voxels, (std::vector<std::uint8_t>{1, 2, 3, 4}));
  EXPECT_EQ(v.origin_mm, Eigen::Vector3d(-10, -20, 30));
  EXPECT_EQ(v.spacing_mm, Eigen::Vector3d(0.5, 0.5, 2));
  EXPECT_EQ(v.directions, Eigen::Matrix3d::Identity());  // RAS -x, -y are LPS +x, +y
}

TEST(VolumeFile, BadInputGivesClearErrors) {
  ScratchDir dir;
  const Volume v = makeVolume(false);
  writeNrrd(dir / "v.nrrd", v);
  writeMetaImage(dir / "v.mha", v);
  const std::vector<std::uint8_t> nrrd = readBytes(dir / "v.nrrd");
  const std::vector<std::uint8_t> mha = readBytes(dir / "v.mha");
  const auto expectField = [](const std::filesystem::path& p, const std::string& field) {
    try {
      readVolume(p);
      ADD_FAILURE() << p << ": no error";
    } catch (const FileError& e) {
      EXPECT_EQ(e.field(), field) << e.what();
    }
  };
  writeBytes(dir / "cut.nrrd", nrrd.data(), nrrd.size() - 10);
  expectField(dir / "cut.nrrd", "data");
  writeBytes(dir / "cut.mha", mha.data(), mha.size() - 1);
  expectField(dir / "cut.mha", "data");
  writeBytes(dir / "cuthead.nrrd", nrrd.data(), 40);
  expectField(dir / "cuthead.nrrd", "header");
  std::string s(nrrd.begin(), nrrd.end());
  std::string t = s;
  t.replace(t.find("type: uint8"), 11, "type: short");
  writeText(dir / "short.nrrd", t);
  expectField(dir / "short.nrrd", "type");
  t = s;
  t.replace(t.find("sizes: 13 7 5"), 13, "sizes: 13 7  ");
  writeText(dir / "sizes.nrrd", t);
  expectField(dir / "sizes.nrrd", "sizes");
  writeText(dir / "magic.nrrd", "P6\n1 1\n255\n");
  expectField(dir / "magic.nrrd", "magic");
  std::string m(mha.begin(), mha.end());
  m.replace(m.find("DimSize = 13 7 5"), 16, "DimSize = 13 7 9");
  writeText(dir / "dims.mha", m);
  expectField(dir / "dims.mha", "data");
  m.replace(m.find("DimSize = 13 7 9"), 16, "DimSize = 999999 99999 9");  // would be 9e11 bytes
  writeText(dir / "huge.mha", m);
  expectField(dir / "huge.mha", "DimSize");
  std::string mh(mha.begin(), mha.end());
  mh.replace(mh.find("DimSize = 13 7 5"), 16, "DimSize = 1000 1000 1000");  // 1e9 bytes (under the cap), file has 455
  writeText(dir / "big.mha", mh);
  expectField(dir / "big.mha", "data");
  EXPECT_THROW(readVolume(dir / "v.png"), FileError);
  EXPECT_THROW(readVolume(dir / "missing.nrrd"), FileError);
  Volume bad = v;
  bad.voxels.pop_back();
  EXPECT_THROW(writeVolume(dir / "bad.nrrd", bad), FileError);
  EXPECT_THROW(writeVolume(dir / "bad.vtk", v), FileError);
}
