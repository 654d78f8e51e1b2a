#pragma once
// Transverse B-mode ultrasound simulator of the digital twin (DESIGN sections 3
// and 7; method and figures: docs/ultrasound.md).
//
// The image has the scanner's geometry (imaging::kScannerGeometry): 640 x 480
// pixels, 80 mm along x_E (lateral, column 320 is the probe centre line
// x_E = 0) by 60 mm along z_E (depth, row 0 is the skin contact line),
// 0.125 mm per pixel: pixel (u, v) is the point x_E = (u - 320) * 0.125 mm,
// z_E = v * 0.125 mm of the image plane y_E = 0.
//
// Each column is one scan line: one ray against the subject's bones
// (Anatomy::raycastBone) gives the first bone surface and its incidence; the
// rows are filled analytically: gel gap, skin line, fat and muscle with
// multiplicative speckle (precomputed textures), fascia lines, an
// angle-dependent bone echo (|cos(incidence)|^p), full acoustic shadow below
// it, attenuation with depth and time-gain compensation, a separable
// point-spread-function blur and log compression. Coupling depends on how far
// each column of the probe face is pressed into the tissue for the given
// contact force: columns that lift off (low force, probe tilted against the
// skin normal) go dark.
//
// Usage (one workspace per thread; the simulator is immutable and shared):
//   const UltrasoundSimulator us;                 // default UltrasoundConfig
//   UltrasoundWorkspace ws(seed);
//   UltrasoundFrame f = us.render(anatomy, R_E, p_E, t, force_N, ws);
//   SpinousGroundTruth gt = us.groundTruth(anatomy, R_E, p_E, t, force_N);
#include <opencv2/core.hpp>

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "sonospine/imaging/bmode_geometry.hpp"
#include "sonospine/sim/anatomy.hpp"

namespace sonospine::sim {

struct UltrasoundConfig {
  /// Image size, pixel spacing and centre column (DESIGN section 3).
  imaging::BModeGeometry geometry = imaging::kScannerGeometry;
  /// 1: one bone ray per column; 2: one per two columns, the others interpolated.
  int columns_per_ray = 1;

  // Acoustics (amplitudes are relative to a normal-incidence bone echo).
  double frequency_MHz = 7.5;
  double attenuation_dB_per_cm_MHz = 0.5;  ///< soft tissue, one way
  double tgc_compensation = 0.85;          ///< fraction of the round-trip attenuation the TGC restores
  double dynamic_range_dB = 50.0;          ///< log compression: white at `white_amplitude`, black DR below
  double white_amplitude = 1.1;
  double noise_amplitude = 0.00005;        ///< electronic noise at the receiver (before TGC)
  double fat_level = 0.013;
  double muscle_level = 0.024;
  double dermis_level = 0.12;
  double skin_entry_level = 0.45;          ///< echo of the gel/skin interface
  double skin_thickness_mm = 1.6;
  double fascia_level = 0.22;
  double bone_level = 1.0;
  double bone_specular_exponent = 2.0;     ///< p of |cos(incidence)|^p
  double bone_diffuse = 0.08;              ///< share of the bone echo independent of incidence
  double shadow_level = 0.0008;            ///< residual echo below bone
  /// The soft tissue between the face and a bone compresses to this at most:
  /// a deeper press pushes the spine down the beam (the twin's tissue model
  /// has no bone contact, so its indentation can exceed the tissue over bone).
  double min_tissue_over_bone_mm = 1.5;

  // Point-spread function (Gaussian, separable). The speckle textures carry the
  // same grain; the blur shapes the echoes of interfaces.
  bool psf_blur = true;
  double psf_axial_sigma_mm = 0.18;
  double psf_lateral_sigma_mm = 0.40;
  double echo_axial_sigma_mm = 0.22;  ///< thickness of interface echoes (pulse length)

  // Coupling of the probe face, per column: with e the local indentation for
  // the force (negative: a gap) and s = e + gel_gap, transmission =
  // min(1, s / (2 gel_gap))^2 (1 - exp(-s / scale)), 0 for s <= 0.
  double gel_gap_mm = 1.0;         ///< the gel film still couples a gap up to this
  double coupling_scale_mm = 3.0;  ///< indentation over which the contact improves

  // Ground truth: the slice thickness and when a spinous process counts as visible.
  double slice_half_thickness_mm = 2.5;
  double visible_min_cos = 0.25;      ///< incidence at the summit within 75 degrees (the echo is still bright)
  double visible_min_coupling = 0.35;
  double visible_neighbourhood_mm = 6.0;  ///< other bone this close laterally must lie deeper ...
  double visible_prominence_mm = 2.0;     ///< ... by at least this

  // Speckle textures (built once by the simulator).
  int texture_rows = 768;
  int texture_cols = 1024;
  std::uint64_t texture_seed = 1;
};

/// Mutable per-thread state: the random stream (textures are shifted by a
/// random offset each frame) and scratch buffers.
class UltrasoundWorkspace {
 public:
  explicit UltrasoundWorkspace(std::uint64_t seed = 1) : rng(seed) {}
  std::mt19937_64 rng;

 private:
  friend class UltrasoundSimulator;
  // Per column (rows are float depths in pixels; bone = +inf when the ray misses).
  std::vector<float> skin, fat, fascia, bone, bone_amplitude, coupling;
  std::vector<int> solid;
  std::vector<double> face_depth, face_k, column_e;
  cv::Mat amplitude, blurred;  ///< CV_32F height x width
};

/// One rendered frame.
struct UltrasoundFrame {
  cv::Mat image;                  ///< CV_8UC1, height x width; owns its pixels
  double time = 0.0;
  double force_N = 0.0;
  double centre_coupling = 0.0;   ///< coupling of the centre column, 0..1
  double coupled_fraction = 0.0;  ///< share of columns with coupling >= 0.5
  double indentation_mm = 0.0;    ///< deepest local indentation of the face for the force
  double bone_displacement_mm = 0.0;  ///< how far the press pushed the spine down the beam
};

/// What the image plane shows of the spinous processes at a pose.
///
/// `visible` and (u, v) describe the spinous process the image actually
/// shows: the top-most point (summit) of the spinous-process bone cut by the
/// image plane, when it is the first bone on its scan line, inside the field
/// of view, faces the probe (|cos(incidence)| >= visible_min_cos), stands
/// out (other bone within visible_neighbourhood_mm beside it lies at least
/// visible_prominence_mm deeper) and its column is coupled. Thoracic spinous processes are long and slanted, so the
/// plane cuts them over most of a segment; between lumbar processes the rays
/// miss them and `visible` is false.
///
/// The tip_* fields are the projection of the nearest spinous-process tip
/// (Vertebra::spinous_tip, with breathing) into the image plane, with
/// `tip_in_slice` when the tip lies within the slice half-thickness in
/// elevation and inside the field of view.
struct SpinousGroundTruth {
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  bool visible = false;
  double u = kNaN, v = kNaN;                ///< pixel of the summit (sub-pixel)
  double lateral_mm = kNaN;                 ///< x_E of the summit (mm), positive towards +x_E
  double depth_mm = kNaN;                   ///< z_E of the summit (mm)
  int level = -1;                           ///< vertebra of the cut spinous process
  double incidence_cos = 0.0;
  double coupling = 0.0;
  double prominence_mm = kNaN;              ///< how much deeper other bone beside it lies (inf: none)
  double bone_displacement_mm = 0.0;        ///< the spine pushed down the beam (see min_tissue_over_bone_mm)

  int tip_level = -1;
  double tip_u = kNaN, tip_v = kNaN;        ///< projection of the nearest tip (pixel)
  double tip_elevation_mm = kNaN;           ///< its y_E (mm)
  bool tip_in_slice = false;
};

class UltrasoundSimulator {
 public:
  explicit UltrasoundSimulator(const UltrasoundConfig& config = {});
  const UltrasoundConfig& config() const { return config_; }

  /// Renders the B-mode frame of the probe at pose (R_E, p_E) (frame E in the
  /// world, DESIGN section 3) over `anatomy` at time t, pressed with
  /// `force_N` (the normal contact force). Uses and advances ws.rng.
  UltrasoundFrame render(const Anatomy& anatomy, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E, double t,
                         double force_N, UltrasoundWorkspace& ws) const;

  /// Ground truth of the spinous process for the same arguments as render().
  SpinousGroundTruth groundTruth(const Anatomy& anatomy, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E,
                                 double t, double force_N) const;

  /// Coupling (0..1) of every column for the pose and force (what render() uses).
  std::vector<double> columnCoupling(const Anatomy& anatomy, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E,
                                     double t, double force_N) const;

  /// Pixel <-> image plane (metres in frame E).
  Eigen::Vector2d pixelOf(double x_E_m, double z_E_m) const;
  double lateralOffset_mm(double u) const { return config_.geometry.lateral_mm(u); }

 private:
  /// How the probe face couples over the frame (render()'s frame statistics).
  struct FaceContact {
    double centre_coupling = 0.0;
    double coupled_fraction = 0.0;
    double indentation_mm = 0.0;
  };
  /// Where this frame's window lies in each speckle texture (pixels).
  struct TextureOffsets {
    int fat_col = 0, fat_row = 0;
    int muscle_col = 0, muscle_row = 0;
    int noise_col = 0, noise_row = 0;
  };
  // The steps of render(), in order; each fills its part of the workspace.
  void castScanLines(const Anatomy& anatomy, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E, double t,
                     UltrasoundWorkspace& ws) const;
  double pushBonesDown(UltrasoundWorkspace& ws) const;  ///< returns the shift in pixels
  FaceContact layOutSkinAndFat(const Anatomy& anatomy, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E,
                               UltrasoundWorkspace& ws) const;
  void placeIntermuscularFascia(UltrasoundWorkspace& ws) const;
  TextureOffsets drawTextureOffsets(UltrasoundWorkspace& ws) const;
  void fillTissueBackground(const TextureOffsets& tx, UltrasoundWorkspace& ws) const;
  void addInterfaceEchoes(const TextureOffsets& tx, UltrasoundWorkspace& ws) const;
  cv::Mat blurAndCompress(UltrasoundWorkspace& ws) const;

  /// The tip_* fields of the ground truth: the nearest spinous-process tip in elevation.
  void findNearestTip(const Anatomy& anatomy, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E, double t,
                      SpinousGroundTruth& gt) const;
  void computeCoupling(const Anatomy& anatomy, const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E, double t,
                       double force_N, std::vector<double>& face_depth, std::vector<double>& face_k,
                       std::vector<double>& column_e) const;
  double transmission(double e_mm) const;

  UltrasoundConfig config_;
  cv::Mat fat_texture_, muscle_texture_, noise_texture_;  ///< CV_32F, mean level folded in
  std::vector<float> gain_row_, noise_row_;               ///< attenuation x TGC, and TGC x noise, per row
  std::vector<std::uint8_t> lut_;                         ///< amplitude -> grey (log compression)
  double lut_scale_ = 1.0;
  std::vector<float> psf_x_, psf_y_;
};

/// A probe pose over the back.
struct ProbePose {
  Eigen::Matrix3d R_E = Eigen::Matrix3d::Identity();
  Eigen::Vector3d p_E = Eigen::Vector3d::Zero();
};

/// The probe centred `lateral_m` (world x) beside the spinous-process line at
/// height y_m, z_E along the inward skin normal, y_E along +y projected on the
/// tangent plane, then tilted by `roll_rad` about y_E (in the image plane) and
/// `pitch_rad` about x_E, and pressed along z_E until the tissue contact
/// model (tissue.hpp, default face) gives force_N at time t.
ProbePose probePoseOnBack(const Anatomy& anatomy, double y_m, double lateral_m, double roll_rad, double pitch_rad,
                          double force_N, double t = 0.0);

/// Ranges of the labelled-frame sampler (docs/ultrasound.md, "Labelled frames").
struct ScanSampling {
  double below_l5_m = 0.005;     ///< positions from this far below the L5 tip ...
  double above_t1_m = 0.005;     ///< ... to this far above the T1 tip (uniform along y)
  double max_offset_m = 0.020;   ///< lateral offset from the spinous-process line, uniform +-
  double max_tilt_deg = 10.0;    ///< tilt against the skin normal, uniform 0..max, random azimuth
  double min_force_N = 5.0;
  double max_force_N = 20.0;
};

/// One sampled probe placement with what it was drawn from.
struct ScanSample {
  ProbePose pose;
  double y_m = 0.0, offset_m = 0.0, roll_rad = 0.0, pitch_rad = 0.0;
  double force_N = 0.0;
  double t = 0.0;  ///< uniform over one breathing period
};

/// Draws a probe placement over the spine (positions, offsets, tilts, forces, breathing phase).
ScanSample sampleScanPose(const Anatomy& anatomy, std::mt19937_64& rng, const ScanSampling& ranges = {});

/// Contrast of an echo at pixel (u, v) against the acoustic shadow beneath it:
/// mean grey of a band 3 mm wide and 0.75 mm high centred on the echo minus the
/// mean grey of the 3 mm wide window 2.5..7.5 mm deeper. The clarity measure
/// of docs/ultrasound.md (it grows with the contact force).
double echoContrast(const cv::Mat& image, double u, double v, double pixel_mm = imaging::kScannerGeometry.pixel_mm);

}  // namespace sonospine::sim
