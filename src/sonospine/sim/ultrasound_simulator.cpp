#include "sonospine/sim/ultrasound_simulator.hpp"

#include <opencv2/imgproc.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "sonospine/sim/tissue.hpp"

namespace sonospine::sim {

using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr int kLutSize = 1 << 15;

/// Rayleigh-distributed speckle: the magnitude of a complex Gaussian field
/// low-passed by the resolution cell (sigmas in pixels), normalised to mean 1.
cv::Mat speckle(int rows, int cols, double sigma_x, double sigma_y, cv::RNG& rng) {
  cv::Mat re(rows, cols, CV_32F), im(rows, cols, CV_32F);
  rng.fill(re, cv::RNG::NORMAL, 0.0, 1.0);
  rng.fill(im, cv::RNG::NORMAL, 0.0, 1.0);
  if (sigma_x > 0.0 || sigma_y > 0.0) {
    cv::GaussianBlur(re, re, cv::Size(0, 0), sigma_x, sigma_y, cv::BORDER_REFLECT);
    cv::GaussianBlur(im, im, cv::Size(0, 0), sigma_x, sigma_y, cv::BORDER_REFLECT);
  }
  cv::Mat mag;
  cv::magnitude(re, im, mag);
  return mag / cv::mean(mag)[0];
}

/// Sparse short bright streaks (fat septa, muscle perimysium), roughly parallel
/// to the skin, blurred to the resolution cell; values 0..~1.
cv::Mat streaks(int rows, int cols, int count, double min_len_px, double max_len_px, double max_angle_rad,
                double sigma_px, cv::RNG& rng) {
  cv::Mat m = cv::Mat::zeros(rows, cols, CV_32F);
  for (int i = 0; i < count; ++i) {
    const double x = rng.uniform(0.0, static_cast<double>(cols));
    const double y = rng.uniform(0.0, static_cast<double>(rows));
    const double len = rng.uniform(min_len_px, max_len_px);
    const double a = rng.uniform(-max_angle_rad, max_angle_rad);
    const double w = rng.uniform(0.4, 1.0);
    const cv::Point p0(cvRound(x - 0.5 * len * std::cos(a)), cvRound(y - 0.5 * len * std::sin(a)));
    const cv::Point p1(cvRound(x + 0.5 * len * std::cos(a)), cvRound(y + 0.5 * len * std::sin(a)));
    cv::line(m, p0, p1, cv::Scalar(w), 1, cv::LINE_8);
  }
  cv::GaussianBlur(m, m, cv::Size(0, 0), sigma_px, 0.6 * sigma_px, cv::BORDER_REFLECT);
  double hi = 0.0;
  cv::minMaxLoc(m, nullptr, &hi);
  return hi > 0.0 ? cv::Mat(m / hi) : m;
}

std::vector<float> gaussianKernel(double sigma_px) {
  const int half = std::max(1, static_cast<int>(std::ceil(3.0 * sigma_px)));
  std::vector<float> k(static_cast<size_t>(2 * half + 1));
  double sum = 0.0;
  for (int i = -half; i <= half; ++i) {
    const double v = std::exp(-0.5 * i * i / (sigma_px * sigma_px));
    k[static_cast<size_t>(i + half)] = static_cast<float>(v);
    sum += v;
  }
  for (float& v : k) v = static_cast<float>(v / sum);
  return k;
}

/// How far behind the face a scan line starts: the twin's tissue model has
/// no bone contact, so a hard press on a thin subject can put the face at or
/// into a bone; rays from behind the face find that bone at a negative depth.
constexpr double kBehind_m = 0.03;

/// First bone along the scan line from the face point o; its depth t is
/// signed (negative: the bone surface lies behind the face).
RayHit scanLine(const Anatomy& anatomy, const Vector3d& o, const Vector3d& dir, double depth_m, double t) {
  RayHit hit = anatomy.raycastBone(o - kBehind_m * dir, dir, kBehind_m + depth_m, t);
  if (hit.hit) hit.t -= kBehind_m;
  return hit;
}

/// How far the spine is pushed down the beam (same unit as the depths): the
/// soft tissue between face and bone compresses to min_layer at most, the
/// rest of the indentation moves the spine (the body and the table give).
template <typename T>
double boneDisplacement(const std::vector<T>& bone_depth, double min_layer) {
  double shallowest = std::numeric_limits<double>::infinity();
  for (const T d : bone_depth) shallowest = std::min(shallowest, static_cast<double>(d));
  return std::isfinite(shallowest) ? std::max(0.0, min_layer - shallowest) : 0.0;
}

}  // namespace

UltrasoundSimulator::UltrasoundSimulator(const UltrasoundConfig& config) : config_(config) {
  const UltrasoundConfig& c = config_;
  if (c.geometry.width_px < 8 || c.geometry.height_px < 8 || !(c.geometry.pixel_mm > 0.0)) {
    throw std::invalid_argument("ultrasound: the image needs at least 8 x 8 pixels of positive size");
  }
  if (c.columns_per_ray != 1 && c.columns_per_ray != 2) {
    throw std::invalid_argument("ultrasound: columns_per_ray must be 1 or 2, not " + std::to_string(c.columns_per_ray));
  }
  if (c.texture_rows < c.geometry.height_px || c.texture_cols < c.geometry.width_px) {
    throw std::invalid_argument("ultrasound: the speckle textures must be at least as large as the image");
  }
  if (!(c.dynamic_range_dB > 0.0) || !(c.white_amplitude > 0.0) || !(c.coupling_scale_mm > 0.0) || c.gel_gap_mm < 0.0) {
    throw std::invalid_argument("ultrasound: dynamic range, white level and coupling range must be positive");
  }
  if (!(c.min_tissue_over_bone_mm >= 0.0)) {
    throw std::invalid_argument("ultrasound: min_tissue_over_bone_mm must be at least 0");
  }

  // Textures: fat (dark, with septa) and muscle (brighter, with perimysium streaks).
  cv::RNG rng(c.texture_seed);
  const double sx = c.psf_lateral_sigma_mm / c.geometry.pixel_mm, sy = c.psf_axial_sigma_mm / c.geometry.pixel_mm;
  const int R = c.texture_rows, C = c.texture_cols;
  const double mm = 1.0 / c.geometry.pixel_mm;
  {
    cv::Mat sp = speckle(R, C, sx, sy, rng);
    const int n = std::max(1, R * C / 5500);
    cv::Mat st = streaks(R, C, n, 3.0 * mm, 10.0 * mm, 0.25, 1.2, rng);
    cv::Mat t = sp.mul(1.0 + 2.2 * st);
    fat_texture_ = t * (c.fat_level / cv::mean(t)[0]);
  }
  {
    cv::Mat sp = speckle(R, C, sx, sy, rng);
    const int n = std::max(1, R * C / 1300);
    cv::Mat st = streaks(R, C, n, 1.0 * mm, 4.0 * mm, 0.35, 1.0, rng);
    cv::Mat t = sp.mul(1.0 + 1.4 * st);
    muscle_texture_ = t * (c.muscle_level / cv::mean(t)[0]);
  }
  noise_texture_ = speckle(R, C, 0.0, 0.0, rng);

  // Attenuation (round trip) partly restored by the TGC; the TGC also amplifies the noise.
  gain_row_.resize(static_cast<size_t>(c.geometry.height_px));
  noise_row_.resize(static_cast<size_t>(c.geometry.height_px));
  for (int r = 0; r < c.geometry.height_px; ++r) {
    const double z_cm = r * c.geometry.pixel_mm * 0.1;
    const double att_dB = 2.0 * c.attenuation_dB_per_cm_MHz * c.frequency_MHz * z_cm;
    gain_row_[static_cast<size_t>(r)] = static_cast<float>(std::pow(10.0, -(1.0 - c.tgc_compensation) * att_dB / 20.0));
    noise_row_[static_cast<size_t>(r)] =
        static_cast<float>(c.noise_amplitude * std::pow(10.0, c.tgc_compensation * att_dB / 20.0));
  }

  // Log compression table over 0 .. 2 white.
  lut_scale_ = kLutSize / (2.0 * c.white_amplitude);
  lut_.resize(kLutSize);
  for (int i = 0; i < kLutSize; ++i) {
    const double a = (i + 0.5) / lut_scale_;
    const double g = 1.0 + 20.0 * std::log10(a / c.white_amplitude) / c.dynamic_range_dB;
    lut_[static_cast<size_t>(i)] = static_cast<std::uint8_t>(std::lround(255.0 * std::clamp(g, 0.0, 1.0)));
  }
  psf_x_ = gaussianKernel(std::max(0.3, sx));
  psf_y_ = gaussianKernel(std::max(0.3, sy));
}

Eigen::Vector2d UltrasoundSimulator::pixelOf(double x_E_m, double z_E_m) const {
  return Eigen::Vector2d(config_.geometry.centre_column + 1e3 * x_E_m / config_.geometry.pixel_mm,
                         1e3 * z_E_m / config_.geometry.pixel_mm);
}

double UltrasoundSimulator::transmission(double e_mm) const {
  // No coupling across an air gap; the gel film couples once it is pressed
  // (quadratic onset over twice its thickness), and with growing contact
  // pressure the transmission rises and saturates.
  const double s = e_mm + config_.gel_gap_mm;
  if (s <= 0.0) return 0.0;
  const double onset = config_.gel_gap_mm > 0.0 ? std::min(1.0, s / (2.0 * config_.gel_gap_mm)) : 1.0;
  return onset * onset * (1.0 - std::exp(-s / config_.coupling_scale_mm));
}

void UltrasoundSimulator::computeCoupling(const Anatomy& anatomy, const Matrix3d& R_E, const Vector3d& p_E, double t,
                                          double force_N, std::vector<double>& face_depth, std::vector<double>& face_k,
                                          std::vector<double>& column_e) const {
  const UltrasoundConfig& c = config_;
  // Sample the face line y_E = 0 every millimetre: depth below the skin along
  // its normal (as the tissue model measures it) and the local stiffness.
  const double x0_mm = -c.geometry.centre_column * c.geometry.pixel_mm;
  const double x1_mm = (c.geometry.width_px - 1 - c.geometry.centre_column) * c.geometry.pixel_mm;
  const int n = std::max(2, static_cast<int>(std::ceil(x1_mm - x0_mm)) + 1);
  const double step_mm = (x1_mm - x0_mm) / (n - 1);
  face_depth.resize(static_cast<size_t>(n));
  face_k.resize(static_cast<size_t>(n));
  double h_max = -1e9;
  for (int i = 0; i < n; ++i) {
    const Vector3d p = p_E + R_E.col(0) * (1e-3 * (x0_mm + step_mm * i));
    const SkinSample sk = anatomy.skin(p.x(), p.y(), t);
    const double nz = 1.0 / std::sqrt(1.0 + sk.dz_dx * sk.dz_dx + sk.dz_dy * sk.dz_dy);
    const double h = (sk.z - p.z()) * nz;
    face_depth[static_cast<size_t>(i)] = h;
    face_k[static_cast<size_t>(i)] = anatomy.stiffness_N_per_m(p.x(), p.y()) / n;
    h_max = std::max(h_max, h);
  }
  // The face presses with force_N: shift the profile by delta (along the beam)
  // so that sum k_i max(0, h_i + delta) = force_N. The pose gives the shape of
  // the gap (tilt against the skin, curvature), the force how deep it sinks.
  double delta = -h_max;
  if (force_N > 0.0 && std::isfinite(force_N)) {
    auto force = [&](double d) {
      double f = 0.0;
      for (int i = 0; i < n; ++i) f += face_k[static_cast<size_t>(i)] * std::max(0.0, face_depth[static_cast<size_t>(i)] + d);
      return f;
    };
    double lo = -h_max, hi = -h_max + 1e-3;
    while (force(hi) < force_N && hi - lo < 1.0) hi = lo + 2.0 * (hi - lo);
    for (int it = 0; it < 50; ++it) {
      const double mid = 0.5 * (lo + hi);
      (force(mid) < force_N ? lo : hi) = mid;
    }
    delta = 0.5 * (lo + hi);
  }
  column_e.resize(static_cast<size_t>(c.geometry.width_px));
  for (int col = 0; col < c.geometry.width_px; ++col) {
    const double x_mm = (col - c.geometry.centre_column) * c.geometry.pixel_mm;
    const double s = std::clamp((x_mm - x0_mm) / step_mm, 0.0, static_cast<double>(n - 1));
    const int i = std::min(n - 2, static_cast<int>(s));
    const double w = s - i;
    const double h = (1.0 - w) * face_depth[static_cast<size_t>(i)] + w * face_depth[static_cast<size_t>(i + 1)];
    column_e[static_cast<size_t>(col)] = 1e3 * (h + delta);
  }
}

std::vector<double> UltrasoundSimulator::columnCoupling(const Anatomy& anatomy, const Matrix3d& R_E, const Vector3d& p_E,
                                                        double t, double force_N) const {
  std::vector<double> fd, fk, e;
  computeCoupling(anatomy, R_E, p_E, t, force_N, fd, fk, e);
  for (double& v : e) v = transmission(v);
  return e;
}

void UltrasoundSimulator::castScanLines(const Anatomy& anatomy, const Matrix3d& R_E, const Vector3d& p_E, double t,
                                        UltrasoundWorkspace& ws) const {
  const UltrasoundConfig& c = config_;
  const int W = c.geometry.width_px, H = c.geometry.height_px;
  const size_t Wz = static_cast<size_t>(W);
  const double px_m = 1e-3 * c.geometry.pixel_mm;
  const double depth_max_m = H * px_m;
  // One ray per scan line (or per two, interpolated) against the bones.
  const Vector3d dir = R_E.col(2);
  const int stride = c.columns_per_ray;
  for (int col = 0; col < W; col += stride) {
    const Vector3d o = p_E + R_E.col(0) * ((col - c.geometry.centre_column) * px_m);
    const RayHit hit = scanLine(anatomy, o, dir, depth_max_m, t);
    const size_t k = static_cast<size_t>(col);
    if (hit.hit) {
      const double cosi = std::abs(hit.normal.dot(dir));
      ws.bone[k] = static_cast<float>(hit.t / px_m);
      ws.bone_amplitude[k] = static_cast<float>(
          c.bone_level * (c.bone_diffuse + (1.0 - c.bone_diffuse) * std::pow(cosi, c.bone_specular_exponent)));
      ws.solid[k] = hit.solid;
    } else {
      ws.bone[k] = kInf;
      ws.bone_amplitude[k] = 0.0f;
      ws.solid[k] = -1;
    }
  }
  if (stride == 2) {
    for (int col = 1; col < W; col += 2) {
      const size_t k = static_cast<size_t>(col);
      const size_t l = k - 1, r = std::min(Wz - 1, k + 1) == k ? l : k + 1;
      if (ws.solid[l] >= 0 && ws.solid[l] == ws.solid[r]) {
        ws.bone[k] = 0.5f * (ws.bone[l] + ws.bone[r]);
        ws.bone_amplitude[k] = 0.5f * (ws.bone_amplitude[l] + ws.bone_amplitude[r]);
        ws.solid[k] = ws.solid[l];
      } else {
        ws.bone[k] = ws.bone[l];
        ws.bone_amplitude[k] = ws.bone_amplitude[l];
        ws.solid[k] = ws.solid[l];
      }
    }
  }
}

double UltrasoundSimulator::pushBonesDown(UltrasoundWorkspace& ws) const {
  const double bone_shift_px = boneDisplacement(ws.bone, config_.min_tissue_over_bone_mm / config_.geometry.pixel_mm);
  if (bone_shift_px > 0.0) {
    for (float& z : ws.bone) z += static_cast<float>(bone_shift_px);
  }
  return bone_shift_px;
}

UltrasoundSimulator::FaceContact UltrasoundSimulator::layOutSkinAndFat(const Anatomy& anatomy, const Matrix3d& R_E,
                                                                       const Vector3d& p_E,
                                                                       UltrasoundWorkspace& ws) const {
  const UltrasoundConfig& c = config_;
  const int W = c.geometry.width_px;
  const double px_m = 1e-3 * c.geometry.pixel_mm;
  // Gel gap and fat (thicker away from the midline, squeezed by the indentation) per column.
  const double fat0_mm = anatomy.subject().fat_thickness_mm;
  const double mid_x = anatomy.midline(p_E.y()).x();
  FaceContact contact;
  double coupled = 0.0, e_max = -1e9;
  for (int col = 0; col < W; ++col) {
    const size_t k = static_cast<size_t>(col);
    const double e = ws.column_e[k];
    e_max = std::max(e_max, e);
    const double T = transmission(e);
    ws.coupling[k] = static_cast<float>(T);
    if (T >= 0.5) coupled += 1.0;
    const double x_world = p_E.x() + R_E(0, 0) * (col - c.geometry.centre_column) * px_m;
    const double d = std::min(1.0, std::pow((x_world - mid_x) / 0.045, 2));
    const double fat_mm = fat0_mm * (1.0 + 0.35 * d);
    const double squeezed = std::max(0.4 * fat_mm, fat_mm - 0.6 * std::max(0.0, e));
    const double skin_mm = std::max(0.0, -e);
    ws.skin[k] = static_cast<float>(skin_mm / c.geometry.pixel_mm);
    ws.fat[k] = static_cast<float>((skin_mm + squeezed) / c.geometry.pixel_mm);
  }
  contact.centre_coupling =
      ws.coupling[static_cast<size_t>(std::clamp(static_cast<int>(std::lround(c.geometry.centre_column)), 0, W - 1))];
  contact.coupled_fraction = coupled / W;
  contact.indentation_mm = e_max;
  return contact;
}

void UltrasoundSimulator::placeIntermuscularFascia(UltrasoundWorkspace& ws) const {
  const UltrasoundConfig& c = config_;
  const int W = c.geometry.width_px, H = c.geometry.height_px;
  const size_t Wz = static_cast<size_t>(W);
  // Halfway down from the fat's base to a deep reference: the bone depth
  // (capped), box-filtered twice over +-6 mm (a smooth, quadratic-spline-like profile).
  const int half = static_cast<int>(std::lround(6.0 / c.geometry.pixel_mm));
  const float cap = static_cast<float>(std::min<double>(H, 48.0 / c.geometry.pixel_mm));
  std::vector<double> prefix(Wz + 1, 0.0), pass(Wz, 0.0);
  for (size_t k = 0; k < Wz; ++k) pass[k] = std::min(ws.bone[k], cap);
  for (int round = 0; round < 2; ++round) {
    for (size_t k = 0; k < Wz; ++k) prefix[k + 1] = prefix[k] + pass[k];
    for (int col = 0; col < W; ++col) {
      const int a = std::max(0, col - half), b = std::min(W, col + half + 1);
      pass[static_cast<size_t>(col)] = (prefix[static_cast<size_t>(b)] - prefix[static_cast<size_t>(a)]) / (b - a);
    }
  }
  for (int col = 0; col < W; ++col) {
    const size_t k = static_cast<size_t>(col);
    const double deep = pass[k];
    ws.fascia[k] =
        deep > ws.fat[k] + 4.0 / c.geometry.pixel_mm ? static_cast<float>(ws.fat[k] + 0.5 * (deep - ws.fat[k])) : kInf;
  }
}

UltrasoundSimulator::TextureOffsets UltrasoundSimulator::drawTextureOffsets(UltrasoundWorkspace& ws) const {
  const UltrasoundConfig& c = config_;
  const int W = c.geometry.width_px, H = c.geometry.height_px;
  auto offset = [&](int range) { return std::uniform_int_distribution<int>(0, range)(ws.rng); };
  TextureOffsets o;
  o.fat_col = offset(c.texture_cols - W);
  o.fat_row = offset(c.texture_rows - H);
  o.muscle_col = offset(c.texture_cols - W);
  o.muscle_row = offset(c.texture_rows - H);
  o.noise_col = offset(c.texture_cols - W);
  o.noise_row = offset(c.texture_rows - H);
  return o;
}

void UltrasoundSimulator::fillTissueBackground(const TextureOffsets& tx, UltrasoundWorkspace& ws) const {
  const UltrasoundConfig& c = config_;
  const int W = c.geometry.width_px, H = c.geometry.height_px;
  // Row pass: tissue background, shadow and noise.
  ws.amplitude.create(H, W, CV_32F);
  const float shadow = static_cast<float>(c.shadow_level / c.muscle_level);
  const float* skin = ws.skin.data();
  const float* fat = ws.fat.data();
  const float* bone = ws.bone.data();
  const float* cpl = ws.coupling.data();
  for (int r = 0; r < H; ++r) {
    float* out = ws.amplitude.ptr<float>(r);
    const float* ft = fat_texture_.ptr<float>(r + tx.fat_row) + tx.fat_col;
    const float* mt = muscle_texture_.ptr<float>(r + tx.muscle_row) + tx.muscle_col;
    const float* nt = noise_texture_.ptr<float>(r + tx.noise_row) + tx.noise_col;
    const float g = gain_row_[static_cast<size_t>(r)], nr = noise_row_[static_cast<size_t>(r)];
    const float rr = static_cast<float>(r);
    for (int k = 0; k < W; ++k) {
      float s = rr < fat[k] ? ft[k] : mt[k];
      s = rr < skin[k] ? 0.0f : s;
      s = rr > bone[k] ? shadow * mt[k] : s;
      out[k] = cpl[k] * g * s + nr * nt[k];
    }
  }
}

void UltrasoundSimulator::addInterfaceEchoes(const TextureOffsets& tx, UltrasoundWorkspace& ws) const {
  const UltrasoundConfig& c = config_;
  const int W = c.geometry.width_px, H = c.geometry.height_px;
  const int mx = tx.muscle_col, my = tx.muscle_row;
  // Column pass: interface echoes (skin, fascias, bone) as Gaussian pulses.
  const double sig = c.echo_axial_sigma_mm / c.geometry.pixel_mm;
  const int reach = static_cast<int>(std::ceil(3.0 * sig));
  const double inv2s2 = 1.0 / (2.0 * sig * sig);
  const double skin_rows = c.skin_thickness_mm / c.geometry.pixel_mm;
  const double tail_rows = 0.45 / c.geometry.pixel_mm;
  for (int col = 0; col < W; ++col) {
    const size_t k = static_cast<size_t>(col);
    const float T = ws.coupling[k];
    if (T <= 0.0f) continue;
    const double zb = ws.bone[k];
    auto tex = [&](int r) { return muscle_texture_.at<float>(r + my, col + mx) / static_cast<float>(c.muscle_level); };
    auto pulse = [&](double z0, double amp, bool above_bone_only) {
      const int r0 = std::max(0, static_cast<int>(std::floor(z0)) - reach);
      const int r1 = std::min(H - 1, static_cast<int>(std::ceil(z0)) + reach);
      for (int r = r0; r <= r1; ++r) {
        if (above_bone_only && r >= zb) break;
        const double d = r - z0;
        const double v = amp * std::exp(-d * d * inv2s2) * (0.6 + 0.4 * tex(r));
        ws.amplitude.at<float>(r, col) += static_cast<float>(T * gain_row_[static_cast<size_t>(r)] * v);
      }
    };
    // Skin: entry echo and the echogenic dermis band (thinner when squeezed).
    const double zs = ws.skin[k];
    pulse(zs, c.skin_entry_level, true);
    const double e = std::max(0.0, ws.column_e[k]);
    const double band = skin_rows * std::max(0.6, 1.0 - 0.05 * e);
    for (int r = std::max(0, static_cast<int>(std::ceil(zs))); r < std::min<double>(H, zs + band) && r < zb; ++r) {
      ws.amplitude.at<float>(r, col) += static_cast<float>(T * gain_row_[static_cast<size_t>(r)] * c.dermis_level * tex(r));
    }
    pulse(ws.fat[k], c.fascia_level, true);
    if (std::isfinite(ws.fascia[k])) pulse(ws.fascia[k], 0.6 * c.fascia_level, true);
    if (std::isfinite(zb)) {
      pulse(zb, ws.bone_amplitude[k], false);
      // A short reverberation tail inside the bone's echo band.
      const double a = 0.35 * ws.bone_amplitude[k];
      for (int r = static_cast<int>(std::ceil(zb)); r < std::min<double>(H, zb + 4.0 * tail_rows); ++r) {
        ws.amplitude.at<float>(r, col) +=
            static_cast<float>(T * gain_row_[static_cast<size_t>(r)] * a * std::exp(-(r - zb) / tail_rows));
      }
    }
  }
}

cv::Mat UltrasoundSimulator::blurAndCompress(UltrasoundWorkspace& ws) const {
  const int W = config_.geometry.width_px, H = config_.geometry.height_px;
  // Point-spread function, then log compression.
  const cv::Mat* src = &ws.amplitude;
  if (config_.psf_blur) {
    cv::sepFilter2D(ws.amplitude, ws.blurred, CV_32F, cv::Mat(psf_x_), cv::Mat(psf_y_), cv::Point(-1, -1), 0.0,
                    cv::BORDER_REPLICATE);
    src = &ws.blurred;
  }
  cv::Mat image(H, W, CV_8UC1);
  const float scale = static_cast<float>(lut_scale_);
  const std::uint8_t* lut = lut_.data();
  for (int r = 0; r < H; ++r) {
    const float* a = src->ptr<float>(r);
    std::uint8_t* o = image.ptr<std::uint8_t>(r);
    for (int k = 0; k < W; ++k) {
      const float i = std::clamp(a[k] * scale, 0.0f, static_cast<float>(kLutSize - 1));
      o[k] = lut[static_cast<int>(i)];
    }
  }
  return image;
}

UltrasoundFrame UltrasoundSimulator::render(const Anatomy& anatomy, const Matrix3d& R_E, const Vector3d& p_E, double t,
                                            double force_N, UltrasoundWorkspace& ws) const {
  const size_t Wz = static_cast<size_t>(config_.geometry.width_px);
  computeCoupling(anatomy, R_E, p_E, t, force_N, ws.face_depth, ws.face_k, ws.column_e);
  for (auto* v : {&ws.skin, &ws.fat, &ws.fascia, &ws.bone, &ws.bone_amplitude, &ws.coupling}) v->resize(Wz);
  ws.solid.resize(Wz);

  castScanLines(anatomy, R_E, p_E, t, ws);
  const double bone_shift_px = pushBonesDown(ws);
  const FaceContact contact = layOutSkinAndFat(anatomy, R_E, p_E, ws);
  placeIntermuscularFascia(ws);
  const TextureOffsets tx = drawTextureOffsets(ws);
  fillTissueBackground(tx, ws);
  addInterfaceEchoes(tx, ws);

  UltrasoundFrame frame;
  frame.image = blurAndCompress(ws);
  frame.time = t;
  frame.force_N = force_N;
  frame.centre_coupling = contact.centre_coupling;
  frame.coupled_fraction = contact.coupled_fraction;
  frame.indentation_mm = contact.indentation_mm;
  frame.bone_displacement_mm = bone_shift_px * config_.geometry.pixel_mm;
  return frame;
}

namespace {

/// The first bone on every scan line of a frame (depths in pixels below the face).
struct BoneColumns {
  std::vector<double> depth;     ///< the first bone where it is a spinous process, else inf
  std::vector<int> solid;        ///< that spinous process's solid (-1: none)
  std::vector<double> cosi;      ///< |cos(incidence)| there
  std::vector<double> any_bone;  ///< the first bone of any part (inf: none)
  std::vector<int> first_solid;  ///< its solid (-1: none)
  int best_col = -1;             ///< the column of the shallowest spinous process (-1: none)
};

BoneColumns castBoneColumns(const UltrasoundConfig& c, const Anatomy& anatomy, const Matrix3d& R_E, const Vector3d& p_E,
                            double t) {
  const int W = c.geometry.width_px, H = c.geometry.height_px;
  const double px_m = 1e-3 * c.geometry.pixel_mm;
  const Vector3d dir = R_E.col(2);
  const auto& solids = anatomy.solids();
  BoneColumns b;
  b.depth.assign(static_cast<size_t>(W), std::numeric_limits<double>::infinity());
  b.solid.assign(static_cast<size_t>(W), -1);
  b.cosi.assign(static_cast<size_t>(W), 0.0);
  b.any_bone.assign(static_cast<size_t>(W), std::numeric_limits<double>::infinity());
  b.first_solid.assign(static_cast<size_t>(W), -1);
  for (int col = 0; col < W; ++col) {
    const Vector3d o = p_E + R_E.col(0) * ((col - c.geometry.centre_column) * px_m);
    const RayHit hit = scanLine(anatomy, o, dir, H * px_m, t);
    const size_t k = static_cast<size_t>(col);
    if (hit.hit) {
      b.any_bone[k] = hit.t / px_m;
      b.first_solid[k] = hit.solid;
    }
    if (!hit.hit || solids[static_cast<size_t>(hit.solid)].part != BonePart::SpinousProcess) continue;
    b.depth[k] = hit.t / px_m;
    b.solid[k] = hit.solid;
    b.cosi[k] = std::abs(hit.normal.dot(dir));
    if (b.best_col < 0 || b.depth[k] < b.depth[static_cast<size_t>(b.best_col)]) b.best_col = col;
  }
  return b;
}

/// The summit of the shallowest spinous process: the run of columns of its
/// flat top (the face pressed onto the bone spans several), the middle
/// column, and the sub-pixel position (u, v) of the summit.
struct Summit {
  int run0 = -1, run1 = -1, col = -1;
  double u = 0.0, v = 0.0;
};

Summit summitOf(const BoneColumns& b, int W) {
  Summit s;
  const int best_col = b.best_col;
  int run0 = best_col, run1 = best_col;
  const double flat = b.depth[static_cast<size_t>(best_col)] + 0.25;
  while (run0 > 0 && b.solid[static_cast<size_t>(run0 - 1)] == b.solid[static_cast<size_t>(best_col)] &&
         b.depth[static_cast<size_t>(run0 - 1)] <= flat) {
    --run0;
  }
  while (run1 < W - 1 && b.solid[static_cast<size_t>(run1 + 1)] == b.solid[static_cast<size_t>(best_col)] &&
         b.depth[static_cast<size_t>(run1 + 1)] <= flat) {
    ++run1;
  }
  s.run0 = run0;
  s.run1 = run1;
  s.col = (run0 + run1) / 2;
  const size_t k = static_cast<size_t>(s.col);
  s.u = 0.5 * (run0 + run1);
  s.v = b.depth[k];
  if (run0 == run1 && s.col > 0 && s.col < W - 1 && b.solid[k - 1] == b.solid[k] && b.solid[k + 1] == b.solid[k]) {
    const double ym = b.depth[k - 1], y0 = b.depth[k], yp = b.depth[k + 1];
    const double den = ym - 2.0 * y0 + yp;
    if (den > 1e-12) {
      const double off = std::clamp(0.5 * (ym - yp) / den, -0.5, 0.5);
      s.u += off;
      s.v = y0 - 0.25 * (ym - yp) * off;
    }
  }
  return s;
}

/// The shallowest bone of other solids within `hood` columns of `col` (pixels; inf: none).
double shallowestNeighbour(const BoneColumns& b, int col, int hood, int W) {
  const int own = b.solid[static_cast<size_t>(col)];
  double neighbours = std::numeric_limits<double>::infinity();
  for (int k = std::max(0, col - hood); k <= std::min(W - 1, col + hood); ++k) {
    if (b.first_solid[static_cast<size_t>(k)] == own) continue;
    neighbours = std::min(neighbours, b.any_bone[static_cast<size_t>(k)]);
  }
  return neighbours;
}

}  // namespace

void UltrasoundSimulator::findNearestTip(const Anatomy& anatomy, const Matrix3d& R_E, const Vector3d& p_E, double t,
                                         SpinousGroundTruth& gt) const {
  const UltrasoundConfig& c = config_;
  const int W = c.geometry.width_px, H = c.geometry.height_px;
  // Nearest tip in elevation.
  double best = 1e9;
  for (const Vertebra& v : anatomy.vertebrae()) {
    const Vector3d tip = v.spinous_tip + anatomy.breathingOffset_m(v.centre.y(), t) * Vector3d::UnitZ();
    const Vector3d q = R_E.transpose() * (tip - p_E);
    if (std::abs(q.y()) < best) {
      best = std::abs(q.y());
      const Eigen::Vector2d uv = pixelOf(q.x(), q.z());
      gt.tip_level = v.level;
      gt.tip_u = uv.x();
      gt.tip_v = uv.y();
      gt.tip_elevation_mm = 1e3 * q.y();
    }
  }
  gt.tip_in_slice = std::abs(gt.tip_elevation_mm) <= c.slice_half_thickness_mm && gt.tip_u >= 0.0 &&
                    gt.tip_u <= W - 1 && gt.tip_v >= 0.0 && gt.tip_v <= H - 1;
}

SpinousGroundTruth UltrasoundSimulator::groundTruth(const Anatomy& anatomy, const Matrix3d& R_E, const Vector3d& p_E,
                                                    double t, double force_N) const {
  const UltrasoundConfig& c = config_;
  const int W = c.geometry.width_px, H = c.geometry.height_px;
  SpinousGroundTruth gt;
  findNearestTip(anatomy, R_E, p_E, t, gt);

  // Summit of the spinous process cut by the image plane: the shallowest
  // scan line whose first bone is a spinous process.
  BoneColumns bones = castBoneColumns(c, anatomy, R_E, p_E, t);
  // The spine pushed down the beam as render() shows it.
  const double shift_px = boneDisplacement(bones.any_bone, c.min_tissue_over_bone_mm / c.geometry.pixel_mm);
  gt.bone_displacement_mm = shift_px * c.geometry.pixel_mm;
  gt.tip_v += shift_px;
  gt.tip_in_slice = gt.tip_in_slice && gt.tip_v <= H - 1;
  for (size_t k = 0; k < static_cast<size_t>(W); ++k) {
    bones.depth[k] += shift_px;
    bones.any_bone[k] += shift_px;
  }
  if (bones.best_col < 0) return gt;
  const Summit summit = summitOf(bones, W);
  const size_t b = static_cast<size_t>(summit.col);
  const std::vector<double> coupling = columnCoupling(anatomy, R_E, p_E, t, force_N);
  gt.u = summit.u;
  gt.v = summit.v;
  gt.lateral_mm = lateralOffset_mm(summit.u);
  gt.depth_mm = summit.v * c.geometry.pixel_mm;
  gt.level = anatomy.solids()[static_cast<size_t>(bones.solid[b])].level;
  gt.incidence_cos = bones.cosi[b];
  gt.coupling = coupling[b];
  // The spinous process must stand out: any other bone within the
  // neighbourhood lies deeper by visible_prominence_mm (a cut through its base
  // between the laminae is not what a sonographer calls the spinous process).
  const int hood = static_cast<int>(std::lround(c.visible_neighbourhood_mm / c.geometry.pixel_mm));
  gt.prominence_mm = (shallowestNeighbour(bones, summit.col, hood, W) - summit.v) * c.geometry.pixel_mm;
  const bool prominent = gt.prominence_mm >= c.visible_prominence_mm;
  const bool interior = summit.run0 > 0 && summit.run1 < W - 1;
  gt.visible = interior && prominent && summit.v < H - 1 && gt.incidence_cos >= c.visible_min_cos &&
               gt.coupling >= c.visible_min_coupling;
  return gt;
}

ProbePose probePoseOnBack(const Anatomy& anatomy, double y_m, double lateral_m, double roll_rad, double pitch_rad,
                          double force_N, double t) {
  const double x = anatomy.midline(y_m).x() + lateral_m;
  const SkinSample sk = anatomy.skin(x, y_m, t);
  const Vector3d n = sk.normal();
  Matrix3d R0;
  R0.col(2) = -n;
  R0.col(1) = (Vector3d::UnitY() - Vector3d::UnitY().dot(n) * n).normalized();
  R0.col(0) = R0.col(1).cross(R0.col(2));
  ProbePose pose;
  pose.R_E = R0 * Eigen::AngleAxisd(roll_rad, Vector3d::UnitY()).toRotationMatrix() *
             Eigen::AngleAxisd(pitch_rad, Vector3d::UnitX()).toRotationMatrix();
  const Vector3d skin_point(x, y_m, sk.z);
  const TissueContactModel tissue;
  ContactState cs;
  auto force = [&](double s) {
    tissue.compute(anatomy, t, pose.R_E, skin_point + s * pose.R_E.col(2), Vector3d::Zero(), Vector3d::Zero(), cs);
    return cs.force_along_minus_zE_N;
  };
  // The force grows monotonically with the depth s along z_E.
  double lo = -0.03, hi = 0.0;
  while (force(hi) < force_N && hi < 0.06) hi += 0.005;
  for (int it = 0; it < 50; ++it) {
    const double mid = 0.5 * (lo + hi);
    (force(mid) < force_N ? lo : hi) = mid;
  }
  pose.p_E = skin_point + 0.5 * (lo + hi) * pose.R_E.col(2);
  return pose;
}

ScanSample sampleScanPose(const Anatomy& anatomy, std::mt19937_64& rng, const ScanSampling& ranges) {
  constexpr double kPi = 3.14159265358979323846;
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const auto& vs = anatomy.vertebrae();
  const double y_lo = vs[kNumVertebrae - 1].spinous_tip.y() - ranges.below_l5_m;
  const double y_hi = vs[0].spinous_tip.y() + ranges.above_t1_m;
  const double rate = anatomy.subject().breathing.rate_hz;
  const double period = rate > 0.0 ? 1.0 / rate : 1.0;
  ScanSample s;
  s.y_m = y_lo + (y_hi - y_lo) * unit(rng);
  s.offset_m = ranges.max_offset_m * (2.0 * unit(rng) - 1.0);
  const double tilt = ranges.max_tilt_deg * kPi / 180.0 * unit(rng), azimuth = 2.0 * kPi * unit(rng);
  s.roll_rad = tilt * std::cos(azimuth);
  s.pitch_rad = tilt * std::sin(azimuth);
  s.force_N = ranges.min_force_N + (ranges.max_force_N - ranges.min_force_N) * unit(rng);
  s.t = period * unit(rng);
  s.pose = probePoseOnBack(anatomy, s.y_m, s.offset_m, s.roll_rad, s.pitch_rad, s.force_N, s.t);
  return s;
}

double echoContrast(const cv::Mat& image, double u, double v, double pixel_mm) {
  if (image.empty() || image.type() != CV_8UC1 || !std::isfinite(u) || !std::isfinite(v)) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  const int half_w = static_cast<int>(std::lround(1.5 / pixel_mm));
  const int c0 = std::max(0, static_cast<int>(std::lround(u)) - half_w);
  const int c1 = std::min(image.cols, static_cast<int>(std::lround(u)) + half_w + 1);
  auto window = [&](double z0_mm, double z1_mm) {
    const int r0 = std::max(0, static_cast<int>(std::lround(v + z0_mm / pixel_mm)));
    const int r1 = std::min(image.rows, static_cast<int>(std::lround(v + z1_mm / pixel_mm)) + 1);
    if (r1 <= r0 || c1 <= c0) return std::numeric_limits<double>::quiet_NaN();
    return cv::mean(image(cv::Range(r0, r1), cv::Range(c0, c1)))[0];
  };
  return window(-0.375, 0.375) - window(2.5, 7.5);
}

}  // namespace sonospine::sim
