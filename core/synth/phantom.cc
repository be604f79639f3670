#include "core/synth/phantom.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <random>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"

namespace haustra::synth {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2.0 * kPi;
double Deg2Rad(double deg) { return deg * kPi / 180.0; }

// cv::cvtColor(BGR2GRAY) weights, B G R.
constexpr double kGrayWeights[3] = {0.114, 0.587, 0.299};

// Largest |b'(u)| of the fold profile b(u) = (1 - u^2)^2: at u = 1/sqrt(3), 8 / (3 sqrt(3)).
constexpr double kProfileMaxSlope = 1.5396;

// Search window (mm along s) around a point within which fold bands are measured.
constexpr double kBandWindowMm = 15.0;

// Ray marching: the smallest step (mm) at distance t is kMinStepMm + kMinStepPerMm * t, about
// a quarter of a pixel's footprint at 320 px / 156 deg; the marcher never walks further than
// kMaxRayMm or more than kMaxSteps steps.
constexpr double kMinStepMm = 0.15;
constexpr double kMinStepPerMm = 0.002;
constexpr double kMaxRayMm = 1500.0;
// Hits are refined until the bracket or |F| is below this (mm).
constexpr double kHitToleranceMm = 1e-5;
constexpr int kMaxSteps = 600;
// Cone marching of a tile stops when it would advance less than this (mm).
constexpr double kConeMinAdvanceMm = 0.5;

// sin(x) to ~1e-9 by reduction to [-pi/2, pi/2] and a Taylor polynomial (std::sin is a tenth of
// a field evaluation). Smooth and odd; its derivative is FastSin(x + pi/2) to the same accuracy.
double FastSin(double x) {
  const double k = std::nearbyint(x / kPi);
  double y = x - k * kPi;  // in [-pi/2, pi/2]
  if (static_cast<int64_t>(k) & 1) y = -y;
  const double y2 = y * y;
  // Taylor to y^15: the remainder at pi/2 is below 1e-9.
  return y * (1.0 + y2 * (-1.0 / 6 + y2 * (1.0 / 120 + y2 * (-1.0 / 5040 + y2 * (1.0 / 362880 +
         y2 * (-1.0 / 39916800 + y2 * (1.0 / 6227020800.0 + y2 * (-1.0 / 1307674368000.0))))))));
}

uint64_t SplitMix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

// Hash of a lattice point to [-1, 1].
double LatticeValue(int64_t i, int64_t j, uint64_t seed) {
  const uint64_t h = SplitMix64(seed ^ (static_cast<uint64_t>(i) * 0x632BE59BD9B4E019ull) ^
                                (static_cast<uint64_t>(j) * 0x85157AF5ull));
  return static_cast<double>(h >> 11) * (2.0 / 9007199254740992.0) - 1.0;
}

// Smooth value noise in [-1, 1] on a lattice of cell size 1, periodic with period_j cells in j.
double ValueNoise(double x, double y, int64_t period_j, uint64_t seed) {
  const double fx = std::floor(x), fy = std::floor(y);
  const int64_t i0 = static_cast<int64_t>(fx);
  int64_t j0 = static_cast<int64_t>(fy);
  const double tx = x - fx, ty = y - fy;
  const double sx = tx * tx * (3.0 - 2.0 * tx), sy = ty * ty * (3.0 - 2.0 * ty);
  j0 = ((j0 % period_j) + period_j) % period_j;
  const int64_t j1 = (j0 + 1) % period_j;
  const double v00 = LatticeValue(i0, j0, seed), v10 = LatticeValue(i0 + 1, j0, seed);
  const double v01 = LatticeValue(i0, j1, seed), v11 = LatticeValue(i0 + 1, j1, seed);
  const double a = v00 + sx * (v10 - v00), b = v01 + sx * (v11 - v01);
  return a + sy * (b - a);
}

// I^(1/gamma) for I in [0, 1] by a table over y = sqrt(I), where the curve y^(2/gamma) is
// nearly linear (relative error < 1e-7 above I = 1e-4).
constexpr int kGammaTableSize = 8192;

std::vector<double> MakeGammaTable(double gamma) {
  std::vector<double> table(kGammaTableSize + 2);
  for (int i = 0; i <= kGammaTableSize + 1; ++i) {
    table[i] = std::pow(std::min(1.0, static_cast<double>(i) / kGammaTableSize), 2.0 / gamma);
  }
  return table;
}

double EncodeGamma(const std::vector<double>& table, double intensity) {
  if (!(intensity > 0.0)) return 0.0;
  if (intensity >= 1.0) return 1.0;
  const double y = std::sqrt(intensity) * kGammaTableSize;
  const int i = static_cast<int>(y);
  const double f = y - i;
  return table[i] + f * (table[i + 1] - table[i]);
}

absl::Status CheckFinitePositive(double v, const char* name) {
  if (!(v > 0.0) || !std::isfinite(v)) {
    return absl::InvalidArgumentError(absl::StrCat(name, " must be positive, got ", v));
  }
  return absl::OkStatus();
}

absl::Status CheckRange(double v, double lo, double hi, const char* name) {
  if (!(v >= lo && v <= hi)) {
    return absl::InvalidArgumentError(
        absl::StrCat(name, " must be in [", lo, ", ", hi, "], got ", v));
  }
  return absl::OkStatus();
}

#define HAUSTRA_RETURN_IF_ERROR(expr)        \
  do {                                       \
    const absl::Status _status = (expr);     \
    if (!_status.ok()) return _status;       \
  } while (0)

absl::Status ValidateFold(const FoldSpec& f, const TubeOptions& tube, int index) {
  const std::string where = absl::StrCat("fold ", index, ": ");
  auto wrap = [&](absl::Status s) {
    return s.ok() ? s : absl::InvalidArgumentError(absl::StrCat(where, s.message()));
  };
  HAUSTRA_RETURN_IF_ERROR(wrap(CheckFinitePositive(f.height_mm, "height_mm")));
  HAUSTRA_RETURN_IF_ERROR(wrap(CheckFinitePositive(f.half_width_mm, "half_width_mm")));
  HAUSTRA_RETURN_IF_ERROR(wrap(CheckRange(f.tilt_deg, 0.0, 30.0, "tilt_deg")));
  HAUSTRA_RETURN_IF_ERROR(wrap(CheckRange(f.asymmetry, 0.0, 0.9, "asymmetry")));
  if (!std::isfinite(f.tilt_azimuth_deg) || !std::isfinite(f.asymmetry_azimuth_deg) ||
      !std::isfinite(f.s_mm)) {
    return absl::InvalidArgumentError(absl::StrCat(where, "non-finite value"));
  }
  if (f.s_mm < tube.s_min_mm || f.s_mm > tube.s_max_mm) {
    return absl::InvalidArgumentError(absl::StrCat(where, "s_mm = ", f.s_mm,
                                                   " is outside the tube [", tube.s_min_mm, ", ",
                                                   tube.s_max_mm, "]"));
  }
  if (f.height_mm * (1.0 + f.asymmetry) > 0.6 * tube.radius_mm) {
    return absl::InvalidArgumentError(
        absl::StrCat(where, "height_mm * (1 + asymmetry) must be <= 0.6 * radius_mm"));
  }
  return absl::OkStatus();
}

// Half extent along s of the zone a fold occupies (its base plus the tilt's sweep).
double BandHalf(const FoldSpec& f, double radius_mm) {
  return f.half_width_mm + radius_mm * std::tan(Deg2Rad(f.tilt_deg));
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Options.

absl::Status FoldLayoutOptions::Validate() const {
  HAUSTRA_RETURN_IF_ERROR(CheckFinitePositive(spacing_mm, "fold_layout.spacing_mm"));
  HAUSTRA_RETURN_IF_ERROR(
      CheckRange(spacing_jitter_mm, 0.0, 0.5 * spacing_mm, "fold_layout.spacing_jitter_mm"));
  HAUSTRA_RETURN_IF_ERROR(CheckRange(height_min_frac, 0.01, 0.5, "fold_layout.height_min_frac"));
  HAUSTRA_RETURN_IF_ERROR(
      CheckRange(height_max_frac, height_min_frac, 0.5, "fold_layout.height_max_frac"));
  HAUSTRA_RETURN_IF_ERROR(CheckFinitePositive(half_width_mm, "fold_layout.half_width_mm"));
  HAUSTRA_RETURN_IF_ERROR(CheckRange(tilt_max_deg, 0.0, 30.0, "fold_layout.tilt_max_deg"));
  HAUSTRA_RETURN_IF_ERROR(CheckRange(asymmetry_max, 0.0, 0.9, "fold_layout.asymmetry_max"));
  if (!std::isfinite(first_s_mm)) return absl::InvalidArgumentError("fold_layout.first_s_mm");
  return absl::OkStatus();
}

absl::Status TubeOptions::Validate() const {
  HAUSTRA_RETURN_IF_ERROR(CheckFinitePositive(radius_mm, "tube.radius_mm"));
  if (bend_radius_mm != 0.0 && !(bend_radius_mm >= 4.0 * radius_mm)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "tube.bend_radius_mm must be 0 (straight) or >= 4 * radius_mm, got ", bend_radius_mm));
  }
  if (!std::isfinite(bend_azimuth_deg) || !std::isfinite(lobe_phase_deg)) {
    return absl::InvalidArgumentError("tube: non-finite azimuth");
  }
  HAUSTRA_RETURN_IF_ERROR(CheckRange(lobe_amplitude, 0.0, 0.2, "tube.lobe_amplitude"));
  HAUSTRA_RETURN_IF_ERROR(CheckRange(radius_variation, 0.0, 0.2, "tube.radius_variation"));
  HAUSTRA_RETURN_IF_ERROR(CheckFinitePositive(radius_wavelength_mm, "tube.radius_wavelength_mm"));
  if (!(s_max_mm > s_min_mm) || !std::isfinite(s_min_mm) || !std::isfinite(s_max_mm)) {
    return absl::InvalidArgumentError("tube: s_max_mm must be > s_min_mm");
  }
  if (bend_radius_mm > 0.0 &&
      std::max(std::abs(s_min_mm), std::abs(s_max_mm)) >= 0.9 * kPi * bend_radius_mm) {
    return absl::InvalidArgumentError(
        "tube: the arc must stay within +-0.9 pi * bend_radius_mm of s = 0");
  }
  return absl::OkStatus();
}

absl::Status ShadingOptions::Validate() const {
  HAUSTRA_RETURN_IF_ERROR(CheckFinitePositive(c_mm2, "shading.c_mm2"));
  HAUSTRA_RETURN_IF_ERROR(CheckRange(gamma, 0.2, 5.0, "shading.gamma"));
  if (!light_offset_mm.allFinite() || light_offset_mm.norm() > 10.0) {
    return absl::InvalidArgumentError("shading.light_offset_mm must be finite and within 10 mm");
  }
  for (int c = 0; c < 3; ++c) {
    HAUSTRA_RETURN_IF_ERROR(CheckRange(albedo_bgr[c], 1e-3, 1.0, "shading.albedo_bgr"));
  }
  HAUSTRA_RETURN_IF_ERROR(CheckRange(specular, 0.0, 10.0, "shading.specular"));
  HAUSTRA_RETURN_IF_ERROR(CheckRange(shininess, 1.0, 1000.0, "shading.shininess"));
  HAUSTRA_RETURN_IF_ERROR(CheckRange(vignetting_power, 0.0, 8.0, "shading.vignetting_power"));
  HAUSTRA_RETURN_IF_ERROR(CheckRange(texture_amplitude, 0.0, 0.5, "shading.texture_amplitude"));
  HAUSTRA_RETURN_IF_ERROR(CheckFinitePositive(texture_scale_mm, "shading.texture_scale_mm"));
  HAUSTRA_RETURN_IF_ERROR(CheckRange(vessel_contrast, 0.0, 0.9, "shading.vessel_contrast"));
  HAUSTRA_RETURN_IF_ERROR(CheckFinitePositive(vessel_scale_mm, "shading.vessel_scale_mm"));
  return absl::OkStatus();
}

absl::Status NoiseOptions::Validate() const {
  HAUSTRA_RETURN_IF_ERROR(CheckRange(read_sigma_gray, 0.0, 64.0, "noise.read_sigma_gray"));
  if (!(full_well_electrons == 0.0 || full_well_electrons >= 10.0) ||
      !std::isfinite(full_well_electrons)) {
    return absl::InvalidArgumentError("noise.full_well_electrons must be 0 (off) or >= 10");
  }
  return absl::OkStatus();
}

absl::Status PhantomOptions::Validate() const {
  HAUSTRA_RETURN_IF_ERROR(tube.Validate());
  HAUSTRA_RETURN_IF_ERROR(fold_layout.Validate());
  HAUSTRA_RETURN_IF_ERROR(shading.Validate());
  HAUSTRA_RETURN_IF_ERROR(noise.Validate());
  for (size_t i = 0; i < folds.size(); ++i) {
    HAUSTRA_RETURN_IF_ERROR(ValidateFold(folds[i], tube, static_cast<int>(i)));
  }
  if (folds.empty()) {
    const double band = fold_layout.half_width_mm +
                        tube.radius_mm * std::tan(Deg2Rad(fold_layout.tilt_max_deg));
    if (fold_layout.spacing_mm - fold_layout.spacing_jitter_mm < 2.0 * band) {
      return absl::InvalidArgumentError(absl::StrCat(
          "fold_layout: folds may overlap: spacing - jitter must be >= 2 (half_width + radius * "
          "tan(tilt_max)) = ",
          2.0 * band, " mm"));
    }
    if (fold_layout.height_max_frac * (1.0 + fold_layout.asymmetry_max) > 0.6) {
      return absl::InvalidArgumentError(
          "fold_layout: height_max_frac * (1 + asymmetry_max) must be <= 0.6");
    }
  }
  return absl::OkStatus();
}

PhantomOptions CleanPhantomOptions() {
  PhantomOptions o;
  o.shading.specular = 0.0;
  o.shading.texture = false;
  o.shading.vignetting_power = 0.0;
  o.noise.read_sigma_gray = 0.0;
  o.noise.full_well_electrons = 0.0;
  return o;
}

// ---------------------------------------------------------------------------------------------
// Centreline.

Centreline::Centreline(double bend_radius_mm, double bend_azimuth_deg)
    : bend_radius_mm_(bend_radius_mm) {
  const double beta = Deg2Rad(bend_azimuth_deg);
  bend_dir_ = Eigen::Vector3d(std::cos(beta), std::sin(beta), 0.0);
  bend_axis_ = Eigen::Vector3d::UnitZ().cross(bend_dir_);
}

Eigen::Isometry3d Centreline::FrameAt(double s_mm) const {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  if (bend_radius_mm_ <= 0.0) {
    t.translation() = Eigen::Vector3d(0, 0, s_mm);
    return t;
  }
  const double alpha = s_mm / bend_radius_mm_;
  t.linear() = Eigen::AngleAxisd(alpha, bend_axis_).toRotationMatrix();
  t.translation() = bend_radius_mm_ * (1.0 - std::cos(alpha)) * bend_dir_ +
                    bend_radius_mm_ * std::sin(alpha) * Eigen::Vector3d::UnitZ();
  return t;
}

TubeCoords Centreline::ToTube(const Eigen::Vector3d& p) const {
  if (bend_radius_mm_ <= 0.0) return TubeCoords{p.z(), p.x(), p.y()};
  const double pb = p.dot(bend_dir_);
  const double pk = p.dot(bend_axis_);
  const double qa = bend_radius_mm_ - pb, qc = p.z();
  const double alpha = std::atan2(qc, qa);
  const double ob = bend_radius_mm_ - std::sqrt(qa * qa + qc * qc);  // offset along b
  // Local offset = ob * b + pk * k expressed in the section's x, y.
  return TubeCoords{bend_radius_mm_ * alpha, ob * bend_dir_.x() + pk * bend_axis_.x(),
                    ob * bend_dir_.y() + pk * bend_axis_.y()};
}

Eigen::Vector3d Centreline::FromTube(const TubeCoords& c) const {
  if (bend_radius_mm_ <= 0.0) return Eigen::Vector3d(c.x_mm, c.y_mm, c.s_mm);
  const Eigen::Isometry3d frame = FrameAt(c.s_mm);
  return frame * Eigen::Vector3d(c.x_mm, c.y_mm, 0.0);
}

double Centreline::SGradientNorm(const TubeCoords& c) const {
  if (bend_radius_mm_ <= 0.0) return 1.0;
  const double ob = c.x_mm * bend_dir_.x() + c.y_mm * bend_dir_.y();
  return bend_radius_mm_ / (bend_radius_mm_ - ob);
}

// ---------------------------------------------------------------------------------------------
// CameraRays.

absl::StatusOr<CameraRays> CameraRays::Create(const Camera& camera, int tile_px) {
  if (tile_px < 1 || tile_px > 64) return absl::InvalidArgumentError("tile_px must be in [1, 64]");
  if (camera.width_px() <= 0 || camera.height_px() <= 0) {
    return absl::InvalidArgumentError("camera has no pixels");
  }
  CameraRays r;
  r.camera_ = camera;
  r.rays_ = camera.RayMap();
  if (!camera.mask().empty()) {
    const float nan = std::numeric_limits<float>::quiet_NaN();
    for (int v = 0; v < r.rays_.rows; ++v) {
      for (int u = 0; u < r.rays_.cols; ++u) {
        if (camera.mask().at<uint8_t>(v, u) == 0) r.rays_.at<cv::Vec3f>(v, u) = {nan, nan, nan};
      }
    }
  }
  r.tile_px_ = tile_px;
  r.tiles_x_ = (camera.width_px() + tile_px - 1) / tile_px;
  r.tiles_y_ = (camera.height_px() + tile_px - 1) / tile_px;
  r.tiles_.resize(static_cast<size_t>(r.tiles_x_) * r.tiles_y_);
  for (int ty = 0; ty < r.tiles_y_; ++ty) {
    for (int tx = 0; tx < r.tiles_x_; ++tx) {
      Tile& tile = r.tiles_[ty * r.tiles_x_ + tx];
      tile.rect = cv::Rect(tx * tile_px, ty * tile_px, tile_px, tile_px) &
                  cv::Rect(0, 0, camera.width_px(), camera.height_px());
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (int v = tile.rect.y; v < tile.rect.y + tile.rect.height; ++v) {
        for (int u = tile.rect.x; u < tile.rect.x + tile.rect.width; ++u) {
          const cv::Vec3f& d = r.rays_.at<cv::Vec3f>(v, u);
          if (std::isnan(d[0])) continue;
          sum += Eigen::Vector3d(d[0], d[1], d[2]);
          tile.any_valid = true;
        }
      }
      if (!tile.any_valid) continue;
      tile.axis = sum.normalized();
      double min_cos = 1.0;
      for (int v = tile.rect.y; v < tile.rect.y + tile.rect.height; ++v) {
        for (int u = tile.rect.x; u < tile.rect.x + tile.rect.width; ++u) {
          const cv::Vec3f& d = r.rays_.at<cv::Vec3f>(v, u);
          if (std::isnan(d[0])) continue;
          min_cos = std::min(min_cos, tile.axis.dot(Eigen::Vector3d(d[0], d[1], d[2]).normalized()));
        }
      }
      tile.half_angle_rad = std::acos(std::clamp(min_cos, -1.0, 1.0)) + 1e-6;
    }
  }
  return r;
}

// ---------------------------------------------------------------------------------------------
// Phantom: field.

struct Phantom::FieldSample {
  TubeCoords tube;
  double f = 0.0;        // rho - r
  double r = 0.0;        // wall radius at (s, phi)
  double rho = 0.0;
  double cos_phi = 1.0, sin_phi = 0.0;
  double dr_ds = 0.0, dr_dphi = 0.0;  // with derivatives
  double band_mm = kBandWindowMm;     // distance in s to the nearest fold zone at this azimuth
  bool in_range = true;               // s within [s_min, s_max]
};

namespace {

// The random fold layout: from first_s_mm every spacing_mm (+- spacing_jitter_mm) while a
// fold's zone fits in the tube, each fold's height, tilt and asymmetry drawn uniformly within
// their bounds (a generator seeded from options.seed).
std::vector<FoldSpec> RandomFoldLayout(const PhantomOptions& options) {
  const FoldLayoutOptions& l = options.fold_layout;
  const double radius = options.tube.radius_mm;
  std::mt19937_64 rng(SplitMix64(options.seed ^ 0xF01D5ull));
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<FoldSpec> folds;
  double s = l.first_s_mm;
  const double band = l.half_width_mm + radius * std::tan(Deg2Rad(l.tilt_max_deg));
  while (s + band <= options.tube.s_max_mm) {
    FoldSpec f;
    f.s_mm = s;
    f.height_mm =
        radius * (l.height_min_frac + (l.height_max_frac - l.height_min_frac) * unit(rng));
    f.half_width_mm = l.half_width_mm;
    f.tilt_deg = l.tilt_max_deg * unit(rng);
    f.tilt_azimuth_deg = 360.0 * unit(rng);
    f.asymmetry = l.asymmetry_max * unit(rng);
    f.asymmetry_azimuth_deg = 360.0 * unit(rng);
    folds.push_back(f);
    s += l.spacing_mm + l.spacing_jitter_mm * (2.0 * unit(rng) - 1.0);
  }
  return folds;
}

// InvalidArgument when the zones of two neighbouring folds (sorted by s) overlap.
absl::Status CheckFoldsApart(const std::vector<FoldSpec>& folds, double radius_mm) {
  for (size_t i = 0; i + 1 < folds.size(); ++i) {
    const double gap = folds[i + 1].s_mm - folds[i].s_mm;
    if (gap < BandHalf(folds[i], radius_mm) + BandHalf(folds[i + 1], radius_mm)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "folds at s = ", folds[i].s_mm, " and ", folds[i + 1].s_mm,
          " mm overlap (each occupies half_width + radius * tan(tilt) on either side)"));
    }
  }
  return absl::OkStatus();
}

// The folds' largest height (with asymmetry, mm) and the largest slopes they give the wall:
// dr/ds, and the numerator of dr/dphi / rho (mm), for the marching's Lipschitz bounds.
struct FoldSlopes {
  double max_height_mm = 0.0;
  double max_slope_s = 0.0;
  double max_slope_phi_mm = 0.0;
};

FoldSlopes MaxFoldSlopes(const std::vector<FoldSpec>& folds, double radius_mm) {
  FoldSlopes b;
  for (const FoldSpec& f : folds) {
    const double sweep = radius_mm * std::tan(Deg2Rad(f.tilt_deg));
    const double h = f.height_mm * (1.0 + f.asymmetry);
    b.max_height_mm = std::max(b.max_height_mm, h);
    const double slope_s = kProfileMaxSlope * h / f.half_width_mm;
    b.max_slope_s = std::max(b.max_slope_s, slope_s);
    b.max_slope_phi_mm = std::max(b.max_slope_phi_mm, f.height_mm * f.asymmetry + slope_s * sweep);
  }
  return b;
}

}  // namespace

void Phantom::BuildFoldTerms() {
  const double radius = options_.tube.radius_mm;
  for (const FoldSpec& f : folds_) {
    FoldTerm t;
    t.s_mm = f.s_mm;
    t.height_mm = f.height_mm;
    t.half_width_mm = f.half_width_mm;
    t.inv_half_width = 1.0 / f.half_width_mm;
    const double sweep = radius * std::tan(Deg2Rad(f.tilt_deg));
    t.band_half_mm = f.half_width_mm + sweep;
    t.tilt_cos = sweep * std::cos(Deg2Rad(f.tilt_azimuth_deg));
    t.tilt_sin = sweep * std::sin(Deg2Rad(f.tilt_azimuth_deg));
    t.asym_cos = f.asymmetry * std::cos(Deg2Rad(f.asymmetry_azimuth_deg));
    t.asym_sin = f.asymmetry * std::sin(Deg2Rad(f.asymmetry_azimuth_deg));
    terms_.push_back(t);
    max_band_half_mm_ = std::max(max_band_half_mm_, t.band_half_mm);
    max_sweep_mm_ = std::max(max_sweep_mm_, sweep);
  }
}

absl::Status Phantom::SetLipschitzBounds() {
  // Lipschitz bounds of F near the wall (rho >= 0.8 of the free radius), with a 15 % margin.
  const TubeOptions& tube = options_.tube;
  const double radius = tube.radius_mm;
  const FoldSlopes slopes = MaxFoldSlopes(folds_, radius);
  const double wall_lo = radius * (1.0 - tube.lobe_amplitude - tube.radius_variation);
  const double wall_hi = radius * (1.0 + tube.lobe_amplitude + tube.radius_variation);
  const double free_radius = wall_lo - slopes.max_height_mm;
  if (free_radius < 0.2 * radius) {
    return absl::InvalidArgumentError("folds and lobes leave less than 0.2 * radius of lumen");
  }
  const double kappa =
      tube.bend_radius_mm > 0 ? tube.bend_radius_mm / (tube.bend_radius_mm - wall_hi) : 1.0;
  const double rho_near = 0.8 * free_radius;
  const double lobe_phi = 3.0 * tube.lobe_amplitude * radius;
  const double var_s = kTwoPi * tube.radius_variation * radius / tube.radius_wavelength_mm;
  lipschitz_wall_ =
      1.15 * std::sqrt(1.0 + std::pow(lobe_phi / rho_near, 2) + std::pow(kappa * var_s, 2));
  lipschitz_fold_ = 1.15 * std::sqrt(1.0 + std::pow(kappa * (var_s + slopes.max_slope_s), 2) +
                                     std::pow((lobe_phi + slopes.max_slope_phi_mm) / rho_near, 2));
  band_kappa_ = 1.05 * kappa;
  return absl::OkStatus();
}

absl::StatusOr<Phantom> Phantom::Create(const PhantomOptions& options) {
  HAUSTRA_RETURN_IF_ERROR(options.Validate());
  Phantom p;
  p.options_ = options;
  const TubeOptions& tube = options.tube;
  p.centreline_ = Centreline(tube.bend_radius_mm, tube.bend_azimuth_deg);
  p.folds_ = options.folds.empty() ? RandomFoldLayout(options) : options.folds;
  std::sort(p.folds_.begin(), p.folds_.end(),
            [](const FoldSpec& a, const FoldSpec& b) { return a.s_mm < b.s_mm; });
  HAUSTRA_RETURN_IF_ERROR(CheckFoldsApart(p.folds_, tube.radius_mm));
  p.BuildFoldTerms();
  HAUSTRA_RETURN_IF_ERROR(p.SetLipschitzBounds());
  p.lobe_cos3_ = tube.lobe_amplitude * std::cos(3.0 * Deg2Rad(tube.lobe_phase_deg));
  p.lobe_sin3_ = tube.lobe_amplitude * std::sin(3.0 * Deg2Rad(tube.lobe_phase_deg));

  // Shading: the gray albedo that the BGR albedo encodes to, the texture's seed, the gamma table.
  const double inv_gamma = 1.0 / options.shading.gamma;
  double g = 0.0;
  for (int c = 0; c < 3; ++c)
    g += kGrayWeights[c] * std::pow(options.shading.albedo_bgr[c], inv_gamma);
  p.gray_albedo_ = std::pow(g, options.shading.gamma);
  p.texture_seed_ = SplitMix64(options.seed ^ 0x7E97u);
  p.gamma_table_ = MakeGammaTable(options.shading.gamma);
  return p;
}

void Phantom::EvalTube(const TubeCoords& c, bool derivatives, FieldSample* out) const {
  const TubeOptions& tube = options_.tube;
  const double radius = tube.radius_mm;
  out->tube = c;
  out->in_range = c.s_mm >= tube.s_min_mm && c.s_mm <= tube.s_max_mm;
  const double rho = std::sqrt(c.x_mm * c.x_mm + c.y_mm * c.y_mm);
  out->rho = rho;
  double cp = 1.0, sp = 0.0;
  if (rho > 1e-12) {
    cp = c.x_mm / rho;
    sp = c.y_mm / rho;
  }
  out->cos_phi = cp;
  out->sin_phi = sp;
  // cos 3phi, sin 3phi from cos phi, sin phi.
  const double c3 = cp * (4.0 * cp * cp - 3.0), s3 = sp * (3.0 - 4.0 * sp * sp);
  const double arg = kTwoPi * c.s_mm / tube.radius_wavelength_mm;
  const double sin_arg = tube.radius_variation > 0.0 ? FastSin(arg) : 0.0;
  double r = radius * (1.0 + c3 * lobe_cos3_ + s3 * lobe_sin3_ + tube.radius_variation * sin_arg);
  double dr_ds = 0.0, dr_dphi = 0.0;
  if (derivatives) {
    dr_ds = radius * tube.radius_variation * FastSin(arg + 0.5 * kPi) * kTwoPi /
            tube.radius_wavelength_mm;
    dr_dphi = radius * 3.0 * (-s3 * lobe_cos3_ + c3 * lobe_sin3_);
  }
  double band = kBandWindowMm;
  // Folds whose zone may lie within the window around s.
  const double lo = c.s_mm - max_band_half_mm_ - kBandWindowMm;
  auto it = std::lower_bound(terms_.begin(), terms_.end(), lo,
                             [](const FoldTerm& t, double v) { return t.s_mm < v; });
  for (; it != terms_.end() && it->s_mm <= c.s_mm + max_band_half_mm_ + kBandWindowMm; ++it) {
    const FoldTerm& t = *it;
    const double centre = t.s_mm + t.tilt_cos * cp + t.tilt_sin * sp;
    const double ds = c.s_mm - centre;
    const double outside = std::abs(ds) - t.half_width_mm;
    if (outside >= 0.0) {
      band = std::min(band, outside);
      continue;
    }
    band = 0.0;
    const double u = ds * t.inv_half_width;
    const double one_minus = 1.0 - u * u;
    const double b = one_minus * one_minus;
    const double h = t.height_mm * (1.0 + t.asym_cos * cp + t.asym_sin * sp);
    r -= h * b;
    if (derivatives) {
      const double db_du = -4.0 * u * one_minus;
      const double dh_dphi = t.height_mm * (-t.asym_cos * sp + t.asym_sin * cp);
      const double dcentre_dphi = -t.tilt_cos * sp + t.tilt_sin * cp;
      dr_ds -= h * db_du * t.inv_half_width;
      dr_dphi -= dh_dphi * b - h * db_du * t.inv_half_width * dcentre_dphi;
    }
  }
  out->r = r;
  out->f = rho - r;
  out->band_mm = band;
  out->dr_ds = dr_ds;
  out->dr_dphi = dr_dphi;
}

void Phantom::EvalWorld(const Eigen::Vector3d& p, bool derivatives, FieldSample* out) const {
  EvalTube(centreline_.ToTube(p), derivatives, out);
}

Eigen::Vector3d Phantom::GradientWorld(const Eigen::Vector3d& p, const FieldSample& f) const {
  const double rho = std::max(f.rho, 1e-9);
  const double gx = f.cos_phi + f.dr_dphi * f.sin_phi / rho;
  const double gy = f.sin_phi - f.dr_dphi * f.cos_phi / rho;
  const double gs = -f.dr_ds * centreline_.SGradientNorm(f.tube);
  const Eigen::Vector3d local(gx, gy, gs);
  if (centreline_.bend_radius_mm() <= 0.0) return local;
  return centreline_.FrameAt(f.tube.s_mm).linear() * local;
}

double Phantom::Field(const Eigen::Vector3d& point_world) const {
  FieldSample f;
  EvalWorld(point_world, false, &f);
  return f.f;
}

Eigen::Vector3d Phantom::OutwardNormal(const Eigen::Vector3d& point_world) const {
  FieldSample f;
  EvalWorld(point_world, true, &f);
  return GradientWorld(point_world, f).normalized();
}

double Phantom::WallRadius(double s_mm, double phi_rad) const {
  FieldSample f;
  EvalTube(TubeCoords{s_mm, std::cos(phi_rad), std::sin(phi_rad)}, false, &f);
  return f.r;
}

// ---------------------------------------------------------------------------------------------
// Phantom: marching.

namespace {

}  // namespace

double Phantom::FreeRadius(const FieldSample& f) const {
  const double neg = -f.f;
  const double by_fold = neg / lipschitz_fold_;
  // Moving by delta changes s by <= kappa delta and a fold's centre s_k(phi) by <= sweep delta /
  // (rho - delta) <= 2 sweep delta / rho for delta <= rho / 2: a ball of radius band_ball stays
  // out of every fold zone, where the wall's own Lipschitz bound holds.
  const double rho = std::max(f.rho, 1e-6);
  const double band_ball =
      std::min(f.band_mm / (band_kappa_ + 2.0 * max_sweep_mm_ / rho), 0.5 * rho);
  const double by_wall = std::min(neg / lipschitz_wall_, band_ball);
  return std::max(by_fold, by_wall);
}

double Phantom::March(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_start,
                      int* evaluations) const {
  FieldSample f;
  double t = t_start;
  EvalWorld(origin + t * dir, false, &f);
  int n = 1;
  if (f.f >= 0.0) {  // the start is in the wall: only possible at t = 0 (camera outside)
    *evaluations += n;
    return t_start > 0.0 ? t_start : -1.0;
  }
  for (int step = 0; step < kMaxSteps; ++step) {
    const double advance = std::max(FreeRadius(f), kMinStepMm + kMinStepPerMm * t);
    const double t_next = t + advance;
    if (t_next > kMaxRayMm) break;
    FieldSample g;
    EvalWorld(origin + t_next * dir, false, &g);
    ++n;
    if (g.f >= 0.0) {
      // Illinois regula falsi on [t, t_next].
      double a = t, fa = f.f, b = t_next, fb = g.f;
      int side = 0;
      double c = b;
      for (int i = 0; i < 40 && b - a > kHitToleranceMm; ++i) {
        c = (a * fb - b * fa) / (fb - fa);
        FieldSample h;
        EvalWorld(origin + c * dir, false, &h);
        ++n;
        if (std::abs(h.f) < 0.1 * kHitToleranceMm) break;
        if (h.f < 0.0) {
          a = c;
          fa = h.f;
          if (side == -1) fb *= 0.5;
          side = -1;
        } else {
          b = c;
          fb = h.f;
          if (side == +1) fa *= 0.5;
          side = +1;
        }
      }
      *evaluations += n;
      // A hit beyond the tube's ends counts as nothing hit.
      return g.in_range ? c : -1.0;
    }
    if (!g.in_range) break;
    t = t_next;
    f = g;
  }
  *evaluations += n;
  return -1.0;
}

std::optional<double> Phantom::Intersect(const Eigen::Vector3d& origin_world,
                                         const Eigen::Vector3d& unit_dir_world) const {
  int evals = 0;
  const double t = March(origin_world, unit_dir_world.normalized(), 0.0, &evals);
  if (t < 0.0) return std::nullopt;
  return t;
}

// ---------------------------------------------------------------------------------------------
// Phantom: shading and rendering.

double Phantom::Texture(double s_mm, double arc_mm, double* vessel) const {
  const ShadingOptions& sh = options_.shading;
  const double circumference = kTwoPi * options_.tube.radius_mm;
  double sum = 0.0, norm = 0.0, amp = 1.0, scale = sh.texture_scale_mm;
  for (int octave = 0; octave < 2; ++octave) {
    const int64_t period = std::max<int64_t>(1, std::llround(circumference / scale));
    const double cell = circumference / period;
    sum += amp * ValueNoise(s_mm / cell, arc_mm / cell, period, texture_seed_ + octave);
    norm += amp;
    amp *= 0.5;
    scale *= 0.5;
  }
  // Vessels: thin lines along the zero set of a domain-warped value noise (the warp bends the
  // lattice's straight cell edges into meandering curves).
  const int64_t vperiod = std::max<int64_t>(1, std::llround(circumference / sh.vessel_scale_mm));
  const double vcell = circumference / vperiod;
  const double x = s_mm / vcell, y = arc_mm / vcell;
  const double warp = 0.9 * ValueNoise(2.0 * x, 2.0 * y, 2 * vperiod, texture_seed_ + 17);
  const double n = ValueNoise(x + warp, y - warp, vperiod, texture_seed_ + 11) +
                   0.5 * ValueNoise(2.0 * x - warp, 2.0 * y + warp, 2 * vperiod,
                                    texture_seed_ + 13);
  const double line = std::max(0.0, 1.0 - std::abs(n) / 0.08);
  *vessel = line * line;
  return sum / norm;
}

double Phantom::ConeMarchStart(const CameraRays::Tile& tile, const Eigen::Vector3d& cam,
                               const Eigen::Matrix3d& r_wc, int* evaluations) const {
  // Advance along the tile's axis while the free ball around the axis point covers the cone.
  double t0 = 0.0;
  const Eigen::Vector3d axis = r_wc * tile.axis;
  const double theta = tile.half_angle_rad;
  for (int i = 0; i < 200; ++i) {
    FieldSample f;
    EvalWorld(cam + t0 * axis, false, &f);
    ++*evaluations;
    if (f.f >= 0.0 || !f.in_range) break;
    const double delta = (FreeRadius(f) - t0 * theta) / (1.0 + theta);
    if (delta < kConeMinAdvanceMm) break;
    t0 += delta;
  }
  return t0;
}

// The light that one surface point receives and the surface there.
struct Phantom::HitShading {
  Eigen::Vector3d normal_world;  // unit, towards the lumen
  double cos_incidence = 0.0;    // Lambert's cosine, >= 0
  double specular = 0.0;         // Blinn-Phong highlight (white)
  double scale = 0.0;            // vignette * C / (distance to the light)^2, 1 / mm^2 * mm^2
  double texture_factor = 1.0;   // albedo factor of the texture, 1 + amplitude * texture
  double vessel = 0.0;           // 0..1, 1 on a vessel's centre line
};

Phantom::HitShading Phantom::ShadeHit(const Eigen::Vector3d& p, const Eigen::Vector3d& dir,
                                      const Eigen::Vector3d& dir_cam, const Eigen::Vector3d& light,
                                      int* evaluations) const {
  const ShadingOptions& sh = options_.shading;
  HitShading hit;
  FieldSample f;
  EvalWorld(p, true, &f);
  ++*evaluations;
  hit.normal_world = -GradientWorld(p, f).normalized();
  const Eigen::Vector3d& n = hit.normal_world;
  Eigen::Vector3d to_light = light - p;
  const double d_light = to_light.norm();
  to_light /= d_light;
  hit.cos_incidence = std::max(0.0, n.dot(to_light));
  if (hit.cos_incidence > 0.0 && sh.specular > 0.0) {
    const Eigen::Vector3d half = (to_light - dir).normalized();
    const double cos_h = n.dot(half);
    // Below cos_h = 1 - 14 / shininess the lobe is under 1e-6 of its peak.
    if (cos_h > 1.0 - 14.0 / sh.shininess)
      hit.specular = sh.specular * std::pow(cos_h, sh.shininess);
  }
  double vignette = 1.0;
  if (sh.vignetting_power > 0.0)
    vignette = std::pow(std::max(0.0, dir_cam.z()), sh.vignetting_power);
  hit.scale = vignette * sh.c_mm2 / (d_light * d_light);
  double tex = 0.0;
  if (sh.texture) {
    double phi = std::atan2(f.sin_phi, f.cos_phi);
    if (phi < 0) phi += kTwoPi;
    tex = Texture(f.tube.s_mm, phi * options_.tube.radius_mm, &hit.vessel);
  }
  hit.texture_factor = 1.0 + sh.texture_amplitude * tex;
  return hit;
}

float Phantom::StoreRadiance(const HitShading& hit, int u, int v, cv::Mat* image_linear) const {
  const ShadingOptions& sh = options_.shading;
  if (!options_.color) {
    const double albedo =
        gray_albedo_ * hit.texture_factor * (1.0 - sh.vessel_contrast * hit.vessel * 0.7);
    const double value = hit.scale * (albedo * hit.cos_incidence + hit.specular);
    image_linear->ptr<float>(v)[u] = static_cast<float>(value);
    return static_cast<float>(value);
  }
  // Vessels darken blue and green more than red.
  constexpr double kVesselTint[3] = {1.0, 1.0, 0.35};
  const double inv_gamma = 1.0 / sh.gamma;
  cv::Vec3f& out_px = image_linear->ptr<cv::Vec3f>(v)[u];
  double gray_encoded = 0.0;
  for (int ch = 0; ch < 3; ++ch) {
    const double albedo = sh.albedo_bgr[ch] * hit.texture_factor *
                          (1.0 - sh.vessel_contrast * hit.vessel * kVesselTint[ch]);
    const double value = hit.scale * (albedo * hit.cos_incidence + hit.specular);
    out_px[ch] = static_cast<float>(value);
    gray_encoded += kGrayWeights[ch] *
                    (value <= 1.0 ? EncodeGamma(gamma_table_, value) : std::pow(value, inv_gamma));
  }
  return static_cast<float>(std::pow(gray_encoded, sh.gamma));
}

void Phantom::RenderTile(const CameraRays& rays, const CameraRays::Tile& tile,
                         const Eigen::Isometry3d& world_from_cam, RenderedFrame* out,
                         cv::Mat* image_linear, int64_t* evaluations) const {
  if (!tile.any_valid) return;
  const Eigen::Vector3d cam = world_from_cam.translation();
  const Eigen::Matrix3d r_wc = world_from_cam.linear();
  const Eigen::Vector3d light = world_from_cam * options_.shading.light_offset_mm;
  int evals = 0;
  const double t0 = ConeMarchStart(tile, cam, r_wc, &evals);
  for (int v = tile.rect.y; v < tile.rect.y + tile.rect.height; ++v) {
    const cv::Vec3f* ray_row = rays.rays_.ptr<cv::Vec3f>(v);
    float* depth_row = out->depth_mm.ptr<float>(v);
    float* linear_row = out->linear.ptr<float>(v);
    cv::Vec3f* normal_row = out->normal_cam.ptr<cv::Vec3f>(v);
    for (int u = tile.rect.x; u < tile.rect.x + tile.rect.width; ++u) {
      const cv::Vec3f& rf = ray_row[u];
      if (std::isnan(rf[0])) continue;
      const Eigen::Vector3d dir_cam = Eigen::Vector3d(rf[0], rf[1], rf[2]).normalized();
      const Eigen::Vector3d dir = r_wc * dir_cam;
      const double t = March(cam, dir, t0, &evals);
      if (t < 0.0) continue;
      const HitShading hit = ShadeHit(cam + t * dir, dir, dir_cam, light, &evals);
      linear_row[u] = StoreRadiance(hit, u, v, image_linear);
      depth_row[u] = static_cast<float>(t);
      const Eigen::Vector3d n_cam = r_wc.transpose() * hit.normal_world;
      normal_row[u] = cv::Vec3f(n_cam.x(), n_cam.y(), n_cam.z());
    }
  }
  *evaluations += evals;
}

absl::StatusOr<RenderedFrame> Phantom::Render(const CameraRays& rays,
                                              const Eigen::Isometry3d& world_from_cam,
                                              uint64_t frame_seed, RenderStats* stats) const {
  if (!world_from_cam.matrix().allFinite()) {
    return absl::InvalidArgumentError("world_from_cam is not finite");
  }
  FieldSample at_cam;
  EvalWorld(world_from_cam.translation(), false, &at_cam);
  if (!(at_cam.f < 0.0) || !at_cam.in_range) {
    const Eigen::Vector3d t = world_from_cam.translation();
    return absl::FailedPreconditionError(absl::StrCat(
        "camera at (", t.x(), ", ", t.y(), ", ", t.z(), ") mm is not inside the lumen (s = ",
        at_cam.tube.s_mm, " mm, ", at_cam.rho, " mm from the axis, wall at ", at_cam.r, " mm)"));
  }
  const Camera& camera = rays.camera();
  const int w = camera.width_px(), h = camera.height_px();
  RenderedFrame out;
  out.depth_mm = cv::Mat(h, w, CV_32F, cv::Scalar(0));
  out.linear = cv::Mat(h, w, CV_32F, cv::Scalar(0));
  out.normal_cam = cv::Mat(h, w, CV_32FC3, cv::Scalar(0, 0, 0));
  const int channels = options_.color ? 3 : 1;
  // Per-channel linear intensity, turned into the 8-bit image by the sensor pass.
  cv::Mat image_linear(h, w, CV_32FC(channels), cv::Scalar::all(0));

  std::atomic<int64_t> evaluations{0};
  auto render_tile_rows = [&](const cv::Range& range) {
    int64_t local = 0;
    for (int ty = range.start; ty < range.end; ++ty) {
      for (int tx = 0; tx < rays.tiles_x_; ++tx) {
        RenderTile(rays, rays.tiles_[ty * rays.tiles_x_ + tx], world_from_cam, &out, &image_linear, &local);
      }
    }
    evaluations += local;
  };
  if (options_.parallel) {
    cv::parallel_for_(cv::Range(0, rays.tiles_y_), render_tile_rows);
  } else {
    render_tile_rows(cv::Range(0, rays.tiles_y_));
  }

  // Sensor: shot noise, response curve, read noise, 8 bits. Seeded per row.
  const NoiseOptions& noise = options_.noise;
  const uint64_t base_seed = SplitMix64(options_.seed ^ SplitMix64(frame_seed ^ 0x5E115Eull));
  out.image = cv::Mat(h, w, options_.color ? CV_8UC3 : CV_8UC1, cv::Scalar::all(0));
  auto encode_rows = [&](const cv::Range& range) {
    for (int v = range.start; v < range.end; ++v) {
      cv::RNG rng(SplitMix64(base_seed + static_cast<uint64_t>(v)));
      const float* lin = image_linear.ptr<float>(v);
      const cv::Vec3f* ray_row = rays.rays_.ptr<cv::Vec3f>(v);
      uint8_t* dst = out.image.ptr<uint8_t>(v);
      for (int u = 0; u < w; ++u) {
        if (std::isnan(ray_row[u][0])) continue;  // beyond the lens: black, no noise
        for (int ch = 0; ch < channels; ++ch) {
          double value = lin[u * channels + ch];
          if (noise.full_well_electrons > 0.0) {
            value += std::sqrt(std::max(0.0, value) / noise.full_well_electrons) * rng.gaussian(1.0);
          }
          double g = 255.0 * EncodeGamma(gamma_table_, std::clamp(value, 0.0, 1.0));
          if (noise.read_sigma_gray > 0.0) g += rng.gaussian(noise.read_sigma_gray);
          dst[u * channels + ch] = static_cast<uint8_t>(std::clamp(std::lround(g), 0L, 255L));
        }
      }
    }
  };
  if (options_.parallel) {
    cv::parallel_for_(cv::Range(0, h), encode_rows);
  } else {
    encode_rows(cv::Range(0, h));
  }

  if (stats != nullptr) {
    const int hits = cv::countNonZero(out.depth_mm);
    stats->hit_pixels = hits;
    stats->field_evaluations_per_pixel =
        static_cast<double>(evaluations.load()) / std::max(1, w * h);
  }
  return out;
}

absl::StatusOr<RenderedFrame> Phantom::Render(const Camera& camera,
                                              const Eigen::Isometry3d& world_from_cam,
                                              uint64_t frame_seed) const {
  absl::StatusOr<CameraRays> rays = CameraRays::Create(camera);
  if (!rays.ok()) return rays.status();
  return Render(*rays, world_from_cam, frame_seed);
}

// ---------------------------------------------------------------------------------------------
// Truth.

io::FoldSet Phantom::FoldRings(int points_per_ring) const {
  io::FoldSet set;
  set.frame = "world";
  set.scale = "metric";
  points_per_ring = std::max(points_per_ring, 8);
  for (size_t k = 0; k < terms_.size(); ++k) {
    const FoldTerm& t = terms_[k];
    FoldRing fold;
    fold.label = static_cast<int>(k);
    fold.closed = true;
    for (int i = 0; i < points_per_ring; ++i) {
      const double phi = kTwoPi * i / points_per_ring;
      const double cp = std::cos(phi), sp = std::sin(phi);
      const double centre = t.s_mm + t.tilt_cos * cp + t.tilt_sin * sp;
      auto radius_at = [&](double s) {
        FieldSample f;
        EvalTube(TubeCoords{s, cp, sp}, false, &f);
        return f.r;
      };
      // Coarse scan of the fold's base, then golden-section refinement of the minimum.
      constexpr int kScan = 40;
      double best_s = centre, best_r = radius_at(centre);
      for (int j = 0; j <= kScan; ++j) {
        const double s = centre - t.half_width_mm + 2.0 * t.half_width_mm * j / kScan;
        const double r = radius_at(s);
        if (r < best_r) {
          best_r = r;
          best_s = s;
        }
      }
      const double step = 2.0 * t.half_width_mm / kScan;
      double a = best_s - step, b = best_s + step;
      constexpr double kInvPhi = 0.6180339887498949;
      double x1 = b - kInvPhi * (b - a), x2 = a + kInvPhi * (b - a);
      double r1 = radius_at(x1), r2 = radius_at(x2);
      for (int it = 0; it < 60 && b - a > 1e-9; ++it) {
        if (r1 < r2) {
          b = x2;
          x2 = x1;
          r2 = r1;
          x1 = b - kInvPhi * (b - a);
          r1 = radius_at(x1);
        } else {
          a = x1;
          x1 = x2;
          r1 = r2;
          x2 = a + kInvPhi * (b - a);
          r2 = radius_at(x2);
        }
      }
      const double s_ridge = 0.5 * (a + b);
      const double r_ridge = radius_at(s_ridge);
      fold.points_world_mm.push_back(
          centreline_.FromTube(TubeCoords{s_ridge, r_ridge * cp, r_ridge * sp}));
    }
    fold.circumference_mm = PolylineLength(fold.points_world_mm, true);
    set.folds.push_back(std::move(fold));
  }
  return set;
}

LightCalibration Phantom::Light() const {
  LightCalibration light;
  light.known = true;
  light.c = options_.shading.c_mm2;
  light.gamma = options_.shading.gamma;
  light.light_offset_mm = options_.shading.light_offset_mm;
  light.albedo = gray_albedo_;
  return light;
}

cv::Mat JpegRoundTrip(const cv::Mat& image, int quality) {
  std::vector<uint8_t> buffer;
  cv::imencode(".jpg", image, buffer, {cv::IMWRITE_JPEG_QUALITY, std::clamp(quality, 0, 100)});
  return cv::imdecode(buffer, image.channels() == 1 ? cv::IMREAD_GRAYSCALE : cv::IMREAD_COLOR);
}

}  // namespace haustra::synth
