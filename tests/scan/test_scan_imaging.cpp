// ScanImaging's end of a recording with compress_sequence: the sequence is
// compressed after everything else is written, and a failure there is
// reported without losing anything.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <Eigen/Geometry>

#include "sonospine/io/sequence_file.hpp"
#include "sonospine/io/volume_file.hpp"
#include "sonospine/scan/scan_imaging.hpp"

using namespace sonospine;

namespace {

/// Records `n` frames of a bright horizontal band while the probe moves 1 mm per frame.
void recordFrames(scan::ScanImaging& imaging, int n) {
  imaging::Image8 image(imaging::kImageWidth, imaging::kImageHeight);
  for (int y = 200; y < 220; ++y)
    for (int x = 0; x < image.width; ++x) image.pixels[static_cast<std::size_t>(y * image.width + x)] = 200;
  for (int k = 0; k < n; ++k)
    imaging.recordFrame(0.1 * k, image, Eigen::Matrix3d::Identity(), Eigen::Vector3d(0.4, 0.001 * k, 0.1), 10.0);
}

scan::ScanImagingConfig compressing() {
  scan::ScanImagingConfig ic;
  ic.detector = "none";
  ic.compress_sequence = true;
  return ic;
}

}  // namespace

TEST(ScanImagingCompression, CompressesTheSequenceAfterTheVolume) {
  const auto dir = std::filesystem::path(::testing::TempDir()) / "scan_imaging_compress";
  std::filesystem::remove_all(dir);
  scan::ScanImaging imaging(dir, compressing());
  recordFrames(imaging, 12);
  const scan::ImagingOutputs out = imaging.finish();
  ASSERT_TRUE(out.sequence_compression.has_value()) << out.sequence_compression_error;
  EXPECT_EQ(out.sequence_compression->frames, 12u);
  EXPECT_EQ(out.sequence_compression->bytes_after, std::filesystem::file_size(out.sequence));
  EXPECT_TRUE(std::filesystem::exists(out.volume));
  EXPECT_EQ(io::readSequenceFile(out.sequence).frames.size(), 12u);
}

TEST(ScanImagingCompression, AFailedCompressionLeavesTheRecordingAndSaysWhy) {
  const auto dir = std::filesystem::path(::testing::TempDir()) / "scan_imaging_compress_fails";
  std::filesystem::remove_all(dir);
  scan::ScanImaging imaging(dir, compressing());
  recordFrames(imaging, 12);
  // The temporary file cannot be created: a non-empty directory is in its place.
  std::filesystem::create_directories(dir / "scan.seq.mha.tmp" / "occupied");
  scan::ImagingOutputs out;
  ASSERT_NO_THROW(out = imaging.finish());
  EXPECT_FALSE(out.sequence_compression.has_value());
  EXPECT_NE(out.sequence_compression_error.find("cannot create"), std::string::npos) << out.sequence_compression_error;
  EXPECT_TRUE(std::filesystem::exists(out.volume));
  EXPECT_TRUE(std::filesystem::exists(out.curvature_json));
  const io::SequenceReadResult seq = io::readSequenceFile(out.sequence);
  EXPECT_EQ(seq.frames.size(), 12u);
  EXPECT_FALSE(seq.truncated);
}

TEST(ScanImagingMeasurement, TheScanMeasuresTheVolumeAsSaved) {
  // A rotated probe: the volume's axes are not the tracker's, and its text header
  // rounds the spacing in the last bit. The scan's curvature numbers are those of
  // the saved volume.nrrd measured again (`sonospine measure --height 1.70`).
  const auto dir = std::filesystem::path(::testing::TempDir()) / "scan_imaging_measure";
  std::filesystem::remove_all(dir);
  scan::ScanImagingConfig ic;
  ic.detector = "none";
  scan::ScanImaging imaging(dir, ic);
  imaging::Image8 image(imaging::kImageWidth, imaging::kImageHeight);
  for (int y = 0; y < image.height; ++y)
    for (int x = 0; x < image.width; ++x)
      image.pixels[static_cast<std::size_t>(y * image.width + x)] =
          static_cast<std::uint8_t>(y > 150 + x / 20 && y < 170 + x / 20 ? 220 : 20 + (x * 7 + y * 3) % 40);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.2, Eigen::Vector3d(0.1, 0.3, 1.0).normalized()).toRotationMatrix();
  for (int k = 0; k < 40; ++k)
    imaging.recordFrame(0.1 * k, image, R, Eigen::Vector3d(0.4 + 0.0002 * k, 0.001 * k, 0.1), 10.0);
  const scan::ImagingOutputs out = imaging.finish();
  const imaging::Volume saved = io::readVolume(out.volume);
  const scan::CurvatureMeasurement again = scan::measureCurvature(saved, scan::curvatureOptionsForHeight(scan::kDefaultHeight_m));
  EXPECT_EQ(out.curvature.dump(), again.json.dump());  // every number, the options included
  EXPECT_TRUE(out.curvature["band_below_skin_mm"].is_array());
}
