// The PLUS device-set configuration reader and the transform repository, on
// PLUS's own sample configuration and on hand-written ones.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/QR>
#include <filesystem>
#include <random>

#include "sonospine/imaging/transform_repository.hpp"
#include "sonospine/io/plus_config.hpp"
#include "sonospine/io/sequence_file.hpp"

using namespace sonospine;

namespace {
const std::filesystem::path kData = std::filesystem::path(SONOSPINE_SOURCE_DIR) / "tests/data/plus";

std::string errorOf(const std::string& xml) {
  try {
    io::parsePlusConfig(xml, "c.xml");
  } catch (const io::FileError& e) {
    return e.what();
  }
  return "(no error)";
}

Eigen::Matrix4d randomRigid(std::mt19937& g) {
  std::normal_distribution<double> nd(0.0, 1.0);
  Eigen::Matrix3d A;
  for (int i = 0; i < 9; ++i) A(i / 3, i % 3) = nd(g);
  Eigen::Matrix3d Q = Eigen::HouseholderQR<Eigen::Matrix3d>(A).householderQ();
  if (Q.determinant() < 0) Q.col(0) *= -1.0;
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = Q;
  m.topRightCorner<3, 1>() = Eigen::Vector3d(nd(g), nd(g), nd(g)) * 100.0;
  return m;
}
}  // namespace

TEST(PlusConfig, ReadsPlussOwnSampleConfiguration) {
  const io::PlusConfig c = io::readPlusConfig(kData / "BoneUltrasound_L14_config.xml");
  ASSERT_EQ(c.transforms.size(), 1u);
  EXPECT_EQ(c.transforms[0].from, "Image");
  EXPECT_EQ(c.transforms[0].to, "Probe");
  EXPECT_DOUBLE_EQ(c.transforms[0].matrix(0, 1), 0.0854272);
  EXPECT_DOUBLE_EQ(c.transforms[0].matrix(1, 3), 50.76);
  EXPECT_DOUBLE_EQ(c.transforms[0].matrix(3, 3), 1.0);
  ASSERT_TRUE(c.reconstruction.has_value());
  const io::PlusReconstructionSettings& r = *c.reconstruction;
  EXPECT_EQ(r.output_spacing_mm, Eigen::Vector3d(0.5, 0.5, 0.5));
  EXPECT_EQ(r.clip_origin, (std::array<int, 2>{0, 0}));
  ASSERT_TRUE(r.clip_size.has_value());
  EXPECT_EQ(*r.clip_size, (std::array<int, 2>{820, 616}));
  EXPECT_EQ(r.interpolation, io::PlusInterpolation::Linear);
  EXPECT_EQ(r.compounding, io::PlusCompounding::Mean);  // Compounding="On"
  EXPECT_TRUE(r.ignored_attributes.empty());  // Optimization only changes speed
  EXPECT_FALSE(r.fill_holes);
  EXPECT_EQ(r.reference_frame, "Reference");
  EXPECT_EQ(r.image_frame, "Image");
  EXPECT_FALSE(r.output_origin_mm || r.output_extent);
}

TEST(PlusConfig, ReadsEveryReconstructionSetting) {
  const io::PlusConfig c = io::parsePlusConfig(R"(<PlusConfiguration version="2.7">
  <CoordinateDefinitions>
    <Transform From="Image" To="Probe" Matrix="0.1 0 0 1  0 0.1 0 2  0 0 0.1 3  0 0 0 1"/>
    <Transform From="Probe" To="Stylus" Matrix="1 0 0 0 0 1 0 0 0 0 1 5 0 0 0 1"/>
  </CoordinateDefinitions>
  <VolumeReconstruction OutputSpacing="0.3 0.3 0.3" ClipRectangleOrigin="10 20" ClipRectangleSize="100 200"
      Interpolation="NEAREST_NEIGHBOR" CompoundingMode="MAXIMUM" FillHoles="On" ReferenceCoordinateFrame="Tracker"
      ImageCoordinateFrame="Image" OutputOrigin="-10 -20.5 3" OutputExtent="0 99 0 49 0 9">
    <HoleFilling>
      <HoleFillingElement Type="STICK" StickLengthLimit="7" NumberOfSticksToUse="3"/>
      <HoleFillingElement Type="GAUSSIAN" Size="5" Stdev="1.5" MinimumKnownVoxelsRatio="0.25"/>
    </HoleFilling>
  </VolumeReconstruction>
</PlusConfiguration>)", "c.xml");
  ASSERT_EQ(c.transforms.size(), 2u);
  EXPECT_EQ(c.transforms[1].matrix(2, 3), 5.0);
  const io::PlusReconstructionSettings& r = *c.reconstruction;
  EXPECT_EQ(r.clip_origin, (std::array<int, 2>{10, 20}));
  EXPECT_EQ(*r.clip_size, (std::array<int, 2>{100, 200}));
  EXPECT_EQ(r.interpolation, io::PlusInterpolation::NearestNeighbor);
  EXPECT_EQ(r.compounding, io::PlusCompounding::Max);
  EXPECT_TRUE(r.fill_holes);
  EXPECT_EQ(r.reference_frame, "Tracker");
  EXPECT_EQ(*r.output_origin_mm, Eigen::Vector3d(-10, -20.5, 3));
  EXPECT_EQ(*r.output_extent, (std::array<int, 6>{0, 99, 0, 49, 0, 9}));
  ASSERT_EQ(r.hole_filling.size(), 2u);
  EXPECT_EQ(r.hole_filling[0].type, "STICK");
  EXPECT_EQ(r.hole_filling[0].stick_length_limit, 7);
  EXPECT_EQ(r.hole_filling[0].number_of_sticks_to_use, 3);
  EXPECT_EQ(r.hole_filling[1].size, 5);
  EXPECT_DOUBLE_EQ(r.hole_filling[1].stdev, 1.5);
  EXPECT_DOUBLE_EQ(r.hole_filling[1].minimum_known_ratio, 0.25);
  // No VolumeReconstruction element: none; defaults when present but empty.
  EXPECT_FALSE(io::parsePlusConfig("<PlusConfiguration/>", "c.xml").reconstruction.has_value());
  auto vr = [](const std::string& attributes) {
    return *io::parsePlusConfig("<PlusConfiguration><VolumeReconstruction OutputSpacing=\"1 1 1\" " + attributes +
                                    "/></PlusConfiguration>", "c.xml").reconstruction;
  };
  EXPECT_EQ(vr("").compounding, io::PlusCompounding::Mean);
  EXPECT_FALSE(vr("").clip_size.has_value());
  EXPECT_EQ(vr("").interpolation, io::PlusInterpolation::NearestNeighbor);
  EXPECT_EQ(vr("Compounding=\"Off\"").compounding, io::PlusCompounding::Latest);
  EXPECT_EQ(vr("Calculation=\"MAXIMUM\"").compounding, io::PlusCompounding::Max);
  EXPECT_EQ(vr("Compounding=\"Off\" CompoundingMode=\"MEAN\"").compounding, io::PlusCompounding::Mean);
  EXPECT_EQ(vr("FanAnglesDeg=\"-30 30\" SkipInterval=\"2\"").ignored_attributes,
            (std::vector<std::string>{"FanAnglesDeg", "SkipInterval"}));
}

TEST(PlusConfig, BadConfigurationsNameTheFileTheLineAndTheAttribute) {
  auto transforms = [](const std::string& body) {
    return "<PlusConfiguration>\n<CoordinateDefinitions>\n" + body + "\n</CoordinateDefinitions>\n</PlusConfiguration>";
  };
  auto reconstruction = [](const std::string& attributes) {
    return "<PlusConfiguration><VolumeReconstruction " + attributes + "/></PlusConfiguration>";
  };
  const std::string identity = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1";
  const std::pair<std::string, std::string> cases[] = {
      {transforms(R"(<Transform From="Image" To="Probe" Matrix="1 0 0 0 0 1 0 0 0 0 1 0"/>)"),
       "c.xml: line 3: <Transform> Matrix: expected 16 numbers, got 12"},
      {transforms(R"(<Transform From="Image" To="Probe" Matrix="1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 x"/>)"), "got 'x'"},
      {transforms("<Transform To=\"Probe\" Matrix=\"" + identity + "\"/>"),
       "<Transform> From: expected the name of a coordinate frame (missing)"},
      {transforms(R"(<Transform From="A" To="B" Matrix="0 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"/>)"), "singular"},
      {transforms("<Transform From=\"A\" To=\"B\" Matrix=\"" + identity + "\"/>\n<Transform From=\"B\" To=\"A\" Matrix=\"" +
                  identity + "\"/>"),
       "line 4: <Transform>: defines B -> A again (first on line 3)"},
      {reconstruction(R"(OutputSpacing="1 1 1" Interpolation="CUBIC")"),
       "Interpolation: expected one of NEAREST_NEIGHBOR, LINEAR, got 'CUBIC'"},
      {reconstruction(R"(OutputSpacing="0.5 0 0.5")"), "OutputSpacing: expected three positive numbers"},
      {reconstruction(""), "OutputSpacing: expected three positive numbers (mm) (missing"},
      {reconstruction(R"(OutputSpacing="1 1 1" FillHoles="On")"), "FillHoles: is On but no"},
      {reconstruction(R"(OutputSpacing="1 1 1" OutputExtent="0 9 5 1 0 1")"), "OutputExtent"},
      {reconstruction(R"(OutputSpacing="1 1 1" CompoundingMode="IMPORTANCE_MASK")"), "not supported"},
      {"<PlusConfiguration><VolumeReconstruction OutputSpacing=\"1 1 1\" FillHoles=\"On\"><HoleFilling>"
       "<HoleFillingElement Type=\"GAUSSIAN\" Size=\"51\"/></HoleFilling></VolumeReconstruction></PlusConfiguration>",
       "Size: expected a kernel of at most 25 voxels"},
      {"<Plus><VolumeReconstruction/></Plus>", "expected a PLUS configuration (root element <PlusConfiguration>), got <Plus>"},
      {"<PlusConfiguration>\n<VolumeReconstruction>\n</PlusConfiguration>", "c.xml: line 2: not well-formed XML"},  // the unclosed element
  };
  for (const auto& [xml, expected] : cases) {
    const std::string e = errorOf(xml);
    EXPECT_NE(e.find(expected), std::string::npos) << e << "\n" << xml;
  }
  const std::string e = errorOf(std::string("<PlusConfiguration><Transform From=\"\x1b[31m\"/></PlusConfiguration>"));
  EXPECT_EQ(e.find('\x1b'), std::string::npos) << e;  // nothing from the file reaches the terminal raw
  EXPECT_THROW(io::readPlusConfig(kData / "missing.xml"), io::FileError);
  EXPECT_THROW(io::readPlusConfig("/dev/zero"), io::FileError);
}

TEST(TransformRepository, SplitsPlusTransformNames) {
  using P = std::pair<std::string, std::string>;
  EXPECT_EQ(imaging::splitTransformName("ProbeToTracker"), (P{"Probe", "Tracker"}));
  EXPECT_EQ(imaging::splitTransformName("ToolToTracker"), (P{"Tool", "Tracker"}));
  EXPECT_EQ(imaging::splitTransformName("StylusTipToStylus"), (P{"StylusTip", "Stylus"}));
  EXPECT_EQ(imaging::splitTransformName("ImageToTransd2"), (P{"Image", "Transd2"}));
  EXPECT_FALSE(imaging::splitTransformName("Tomato").has_value());
  EXPECT_FALSE(imaging::splitTransformName("ImageTo").has_value());
}

TEST(TransformRepository, ComposesAndInvertsAlongTheChain) {
  std::mt19937 g(3);
  const Eigen::Matrix4d image_probe = randomRigid(g), probe_tracker = randomRigid(g), ref_tracker = randomRigid(g);
  imaging::TransformRepository repo;
  repo.set("Image", "Probe", image_probe);
  repo.set("Probe", "Tracker", probe_tracker);
  repo.set("Reference", "Tracker", ref_tracker);
  repo.set("Stylus", "Tracker", randomRigid(g), false);
  const Eigen::Matrix4d want = ref_tracker.inverse() * probe_tracker * image_probe;
  EXPECT_LT((repo.get("Image", "Reference") - want).norm(), 1e-9);
  EXPECT_LT((repo.get("Reference", "Image") * want - Eigen::Matrix4d::Identity()).norm(), 1e-9);
  EXPECT_EQ(repo.get("Probe", "Probe"), Eigen::Matrix4d::Identity());
  EXPECT_FALSE(repo.find("Image", "Stylus").has_value());
  try {
    repo.get("Image", "Stylus");
    ADD_FAILURE();
  } catch (const imaging::TransformChainError& e) {
    const std::string w = e.what();
    EXPECT_NE(w.find("no chain of transforms from Image to Stylus (one exists only through an INVALID transform)"), std::string::npos) << w;
    EXPECT_NE(w.find("StylusToTracker (INVALID)"), std::string::npos) << w;
  }
  EXPECT_THROW(repo.get("Image", "Room"), imaging::TransformChainError);
  // Replacing a link (either direction) replaces it.
  repo.set("Tracker", "Reference", ref_tracker.inverse());
  EXPECT_LT((repo.get("Image", "Reference") - want).norm(), 1e-9);
}

TEST(TransformRepository, PlusSampleRecordingGivesImageToReferenceForEveryFrame) {
  // Every frame of PLUS's bone recording reaches Reference: Image -> Probe from
  // the configuration, Probe -> Tracker and Reference -> Tracker from the frame.
  const std::filesystem::path file = kData / "BoneUltrasound_L14.igs.mha";
  const io::PlusConfig c = io::readPlusConfig(kData / "BoneUltrasound_L14_config.xml");
  const io::SequenceReadResult seq = io::readSequenceFile(file);
  ASSERT_EQ(seq.frames.size(), 21u);
  for (std::size_t k = 0; k < seq.frames.size(); ++k) {
    const auto& f = seq.frames[k];
    const std::vector<io::RecordedTransform> rec = io::recordedTransforms(f, "ProbeToTracker", file, k);
    ASSERT_EQ(rec.size(), 3u);  // ProbeToTracker, ReferenceToTracker, StylusToTracker
    imaging::TransformRepository repo;
    for (const io::PlusTransform& t : c.transforms) repo.set(t.from, t.to, t.matrix);
    EXPECT_FALSE(repo.find("Image", "Reference").has_value());
    Eigen::Matrix4d ref_tracker = Eigen::Matrix4d::Zero();
    for (const io::RecordedTransform& t : rec) {
      repo.set(t.from, t.to, t.matrix, t.valid);
      if (t.from == "Reference") ref_tracker = t.matrix;
    }
    // By hand: Tracker <- Probe <- Image, then Reference <- Tracker.
    const Eigen::Matrix4d want = ref_tracker.inverse() * f.probe_to_tracker * c.transforms[0].matrix;
    EXPECT_LT((repo.get("Image", "Reference") - want).norm(), 1e-9 * want.norm());
  }
  // A malformed recorded transform names its field.
  imaging::TrackedFrame bad = seq.frames[0];
  bad.fields["ReferenceToTrackerTransform"] = "1 2 3";
  try {
    io::recordedTransforms(bad, "ProbeToTracker", file, 7);
    ADD_FAILURE();
  } catch (const io::FileError& e) {
    EXPECT_NE(std::string(e.what()).find("Seq_Frame0007_ReferenceToTrackerTransform"), std::string::npos) << e.what();
  }
}

TEST(PlusConfig, ReconstructsPlussBoneRecordingInItsReferenceFrame) {
  // The whole chain on PLUS's own files: every filled voxel lies within a voxel
  // of some frame's image plane (by hand: Image -> Probe -> Tracker -> Reference),
  // and the voxel around a frame's centre pixel is filled.
  const std::filesystem::path file = kData / "BoneUltrasound_L14.igs.mha";
  const io::PlusConfig c = io::readPlusConfig(kData / "BoneUltrasound_L14_config.xml");
  io::SequenceReadOptions ro;
  ro.keep_unusable_frames = true;
  const io::SequenceReadResult seq = io::readSequenceFile(file, ro);
  const io::ReferencedFrames rf = io::referencedFrames(seq, c, "ProbeToTracker", file);
  ASSERT_EQ(rf.frames.size(), 21u);
  const imaging::PlusStyleResult r = imaging::reconstructAsPlus(rf.frames, io::plusStyleConfig(*c.reconstruction, 1u << 30));
  const imaging::Volume& v = r.volume;
  EXPECT_EQ(v.spacing_mm, Eigen::Vector3d::Constant(0.5));
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(std::remainder(v.origin_mm[a], 0.5), 0.0, 1e-9);  // on the 0.5 mm lattice
  std::vector<Eigen::Matrix4d> image_to_ref;
  for (std::size_t k = 0; k < seq.frames.size(); ++k) {
    Eigen::Matrix4d ref_tracker = Eigen::Matrix4d::Zero();
    for (const io::RecordedTransform& t : io::recordedTransforms(seq.frames[k], "ProbeToTracker", file, k))
      if (t.from == "Reference") ref_tracker = t.matrix;
    image_to_ref.push_back(ref_tracker.inverse() * seq.frames[k].probe_to_tracker * c.transforms[0].matrix);
  }
  std::size_t checked = 0, far = 0;
  for (int kk = 0; kk < v.size[2]; kk += 3)
    for (int j = 0; j < v.size[1]; j += 3)
      for (int i = 0; i < v.size[0]; i += 3) {
        if (r.accumulation[v.index(i, j, kk)] == 0) continue;
        const Eigen::Vector3d p = v.indexToPoint(Eigen::Vector3d(i, j, kk));
        double best = 1e300;
        for (const Eigen::Matrix4d& m : image_to_ref) {
          const Eigen::Vector3d n = m.block<3, 1>(0, 0).cross(m.block<3, 1>(0, 1)).normalized();
          best = std::min(best, std::abs(n.dot(p - m.block<3, 1>(0, 3))));
        }
        ++checked;
        far += best > std::sqrt(3.0) * 0.5 + 1e-6;
      }
  EXPECT_GT(checked, 1000u);
  EXPECT_EQ(far, 0u);
  for (std::size_t k : {0u, 10u, 20u}) {
    const Eigen::Vector3d centre = (image_to_ref[k] * Eigen::Vector4d(410, 308, 0, 1)).head<3>();
    const Eigen::Vector3d idx = v.pointToIndex(centre);
    const int i = static_cast<int>(std::floor(idx.x())), j = static_cast<int>(std::floor(idx.y())),
              kk = static_cast<int>(std::floor(idx.z()));
    EXPECT_NE(r.accumulation[v.index(i, j, kk)], 0u) << k;
  }
}

TEST(PlusConfig, FramesWhoseChainNeedsAnInvalidTransformAreSkipped) {
  // PLUS's N-wire recording: every StylusToTracker is INVALID.
  const std::filesystem::path file = kData / "NwirePhantomFreehand.igs.mha";
  io::SequenceReadOptions ro;
  ro.keep_unusable_frames = true;
  const io::SequenceReadResult seq = io::readSequenceFile(file, ro);
  ASSERT_EQ(seq.frames.size(), 97u);
  const std::string calibration = R"(<Transform From="Image" To="Probe" Matrix="0 0.085 0 12  -0.085 0 0 50  0 0 0.085 0  0 0 0 1"/>)";
  auto config = [&](const std::string& reference) {
    return io::parsePlusConfig("<PlusConfiguration><CoordinateDefinitions>" + calibration +
                                   "</CoordinateDefinitions><VolumeReconstruction OutputSpacing=\"1 1 1\" ReferenceCoordinateFrame=\"" +
                                   reference + "\"/></PlusConfiguration>",
                               "n.xml");
  };
  const io::ReferencedFrames ok = io::referencedFrames(seq, config("Reference"), "ProbeToTracker", file);
  EXPECT_EQ(ok.frames.size(), 97u);
  // Read with no transform of its own (every transform in the fields), as --plus-config does: the same chains.
  io::SequenceReadOptions all = ro;
  all.transform_name.clear();
  const io::SequenceReadResult seq_all = io::readSequenceFile(file, all);
  const io::ReferencedFrames same = io::referencedFrames(seq_all, config("Reference"), "", file);
  ASSERT_EQ(same.frames.size(), 97u);
  EXPECT_LT((same.frames[40].image_to_reference - ok.frames[40].image_to_reference).norm(), 1e-12);
  EXPECT_EQ(io::recordedTransforms(seq_all.frames[0], "", file, 0).size(), 3u);
  const io::ReferencedFrames stylus = io::referencedFrames(seq, config("Stylus"), "ProbeToTracker", file);
  EXPECT_EQ(stylus.frames.size(), 0u);
  EXPECT_EQ(stylus.skipped_transform, 97u);
  try {
    io::referencedFrames(seq, config("Room"), "ProbeToTracker", file);
    ADD_FAILURE();
  } catch (const io::FileError& e) {
    const std::string w = e.what();
    EXPECT_NE(w.find("Seq_Frame0000: no chain of transforms from Image to Room; known: ImageToProbe, ProbeToTracker"), std::string::npos) << w;
  }
}
