// The phantom: a segment of colon with known truth, rendered by ray casting.
//
// Geometry. A tube around a centreline that is a circular arc of radius bend_radius_mm (a
// straight line when it is 0) in a plane through the z axis. Points are addressed in tube
// coordinates (s, x, y): s is the arc length along the centreline, (x, y) the position in the
// cross-section, in a frame that turns with the centreline (at s = 0 it is the world x, y). The
// wall is the implicit surface F = rho - r(s, phi) = 0 with rho = |(x, y)|, phi = atan2(y, x),
//   r(s, phi) = R (1 + lobe cos(3 (phi - lobe_phase)) + variation sin(2 pi s / wavelength + ph))
//               - sum_k h_k(phi) b((s - s_k(phi)) / w_k)
// where the three lobes stand for the taeniae, b(u) = (1 - u^2)^2 on |u| < 1 is a fold's
// profile, s_k(phi) = s_k + R tan(tilt_k) cos(phi - tilt_azimuth_k) tilts the fold's plane and
// h_k(phi) = h_k (1 + asymmetry_k cos(phi - asymmetry_azimuth_k)) makes it uneven. F < 0 is the
// lumen. A fold's ridge ring is, at each azimuth phi, the point of least r(s, phi) near s_k(phi).
//
// World frame = tube frame: origin on the centreline at s = 0, z along the centreline's tangent
// there, x and y the cross-section axes at s = 0 (a camera on the axis at s = 0 looking down it
// with no roll has world_from_cam = identity). Millimetres throughout.
//
// Imaging (Xu et al., Fig. 2). A point light at light_offset_mm in camera coordinates lights a
// Lambertian surface with a Blinn-Phong specular lobe; irradiance falls with the square of the
// distance d from the light:
//   I = vignette(theta) * C * (albedo cos(incidence) + specular (n.h)^shininess) / d^2
// (I linear, 1 = full scale). Noise: shot noise of variance I / full_well_electrons in I, then
// the sensor response g = 255 I^(1/gamma), then Gaussian read noise of sigma gray levels, rounded
// to 8 bits. With texture, specular, vignetting and noise off, the light.yaml that Light()
// returns inverts exactly: I = C * albedo * cos / d^2 (albedo = the gray albedo, see Light()).
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/light.h"
#include "core/io/sequence.h"

namespace haustra::synth {

// One haustral fold: a ridge protruding inward from the wall.
struct FoldSpec {
  double s_mm = 35.0;             // position of the ridge along the centreline (arc length)
  double height_mm = 7.0;         // mean inward protrusion of the ridge, > 0
  double half_width_mm = 4.0;     // half width of the fold's base along the axis, > 0
  double tilt_deg = 0.0;          // angle between the ridge plane and the cross-section, [0, 30]
  double tilt_azimuth_deg = 0.0;  // azimuth where the ridge lies furthest along +s
  double asymmetry = 0.0;         // height varies by +-asymmetry with azimuth, [0, 0.9]
  double asymmetry_azimuth_deg = 0.0;  // azimuth of the highest point
};

// Folds placed along the tube when PhantomOptions::folds is empty, drawn from the seed.
struct FoldLayoutOptions {
  double first_s_mm = 35.0;          // first fold ahead of s = 0
  double spacing_mm = 25.0;          // mean distance between folds
  double spacing_jitter_mm = 3.0;    // uniform +- jitter of each spacing
  double height_min_frac = 0.20;     // fold height as a fraction of the tube radius, drawn
  double height_max_frac = 0.35;     //   uniformly in [min, max]
  double half_width_mm = 4.0;        // half width of every fold's base
  double tilt_max_deg = 12.0;        // tilt drawn uniformly in [0, max], azimuth uniform
  double asymmetry_max = 0.50;       // asymmetry drawn uniformly in [0, max], azimuth uniform
  absl::Status Validate() const;
};

struct TubeOptions {
  double radius_mm = 25.0;             // nominal radius R of the wall
  double bend_radius_mm = 500.0;       // radius of the centreline's arc; 0 = straight
  double bend_azimuth_deg = 0.0;       // direction (in the x-y plane at s = 0) the tube bends to
  double lobe_amplitude = 0.06;        // three-lobed cross-section (taeniae), fraction of R
  double lobe_phase_deg = 90.0;        // azimuth of one lobe's maximum
  double radius_variation = 0.04;      // slow change of the radius along s, fraction of R
  double radius_wavelength_mm = 110.0;  // its wavelength
  double s_min_mm = -60.0;             // the tube spans s in [s_min, s_max]; rays leaving it
  double s_max_mm = 500.0;             //   are "nothing hit" (depth 0, black)
  absl::Status Validate() const;
};

struct ShadingOptions {
  // Radiance constant C of I = C albedo cos / d^2 (mm^2). Fixed exposure: with the default
  // albedo, tissue facing the light at 20 mm has red at I = 0.9 of full scale and gray at
  // I = 0.43 (g = 174); at 120 mm and 60 deg incidence gray is g = 25 (the dark lumen).
  double c_mm2 = 450.0;
  double gamma = 2.2;                  // sensor response g = I^(1/gamma)
  Eigen::Vector3d light_offset_mm = Eigen::Vector3d::Zero();  // light position in camera coords
  // Linear albedo of the tissue per channel, B G R (pinkish). Gray rendering uses the albedo
  // that cv::cvtColor(BGR2GRAY) of the colour rendering sees (LightCalibration::albedo).
  Eigen::Vector3d albedo_bgr = Eigen::Vector3d(0.22, 0.26, 0.80);
  double specular = 0.30;              // Blinn-Phong weight (white), 0 = Lambertian only
  double shininess = 300.0;            // Blinn-Phong exponent
  double vignetting_power = 0.0;       // vignette = cos(theta)^power, 0 = off
  bool texture = true;                 // albedo variation and vessels fixed to the surface
  double texture_amplitude = 0.12;     // relative albedo variation (fractal value noise)
  double texture_scale_mm = 6.0;       // feature size of the coarsest octave
  double vessel_contrast = 0.25;       // darkening along the vessels, 0 = none
  double vessel_scale_mm = 9.0;        // spacing of the vessel network
  absl::Status Validate() const;
};

struct NoiseOptions {
  double read_sigma_gray = 1.5;          // Gaussian noise in gray levels (of 255), after gamma
  double full_well_electrons = 4000.0;   // shot noise: var(I) = I / full_well; 0 = no shot noise
  absl::Status Validate() const;
};

struct PhantomOptions {
  TubeOptions tube;
  std::vector<FoldSpec> folds;  // empty = generated from fold_layout and seed
  FoldLayoutOptions fold_layout;
  ShadingOptions shading;
  NoiseOptions noise;
  bool color = true;        // BGR (CV_8UC3); false = gray (CV_8UC1)
  bool parallel = false;    // render rows with cv::parallel_for_ (same result as serial)
  uint64_t seed = 1;        // folds, texture and (with the frame seed) noise
  absl::Status Validate() const;
};

// Options with every non-geometric effect off: no noise, texture or specular (photometric
// tests).
PhantomOptions CleanPhantomOptions();

// Tube coordinates of a point (see the top of this file).
struct TubeCoords {
  double s_mm = 0.0;
  double x_mm = 0.0;
  double y_mm = 0.0;
};

// The centreline: a circular arc (or a line) starting at the world origin along +z.
class Centreline {
 public:
  Centreline() = default;
  // bend_radius_mm = 0: straight. bend_azimuth_deg: direction of the bend in the x-y plane.
  Centreline(double bend_radius_mm, double bend_azimuth_deg);

  // world_from_section: origin on the centreline at s, z along the tangent, x, y the
  // cross-section axes (transported along the arc without twist).
  Eigen::Isometry3d FrameAt(double s_mm) const;
  Eigen::Vector3d PointAt(double s_mm) const { return FrameAt(s_mm).translation(); }
  TubeCoords ToTube(const Eigen::Vector3d& point_world) const;
  Eigen::Vector3d FromTube(const TubeCoords& c) const;
  // |grad s| at a point: 1 on a straight tube, R_bend / (R_bend + offset) on the arc.
  double SGradientNorm(const TubeCoords& c) const;
  double bend_radius_mm() const { return bend_radius_mm_; }

 private:
  double bend_radius_mm_ = 0.0;
  Eigen::Vector3d bend_dir_ = Eigen::Vector3d::UnitX();  // b: unit, in the x-y plane
  Eigen::Vector3d bend_axis_ = Eigen::Vector3d::UnitY();  // k = z x b
};

// A camera with its per-pixel rays and the cones of its pixel tiles, computed once and reused
// for every frame (the rays cost about as much as a render).
class CameraRays {
 public:
  static absl::StatusOr<CameraRays> Create(const Camera& camera, int tile_px = 8);
  const Camera& camera() const { return camera_; }
  const cv::Mat& rays() const { return rays_; }  // CV_32FC3, NaN beyond the field of view

 private:
  friend class Phantom;
  struct Tile {
    cv::Rect rect;
    Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  // unit ray of the tile's cone
    double half_angle_rad = 0.0;   // largest angle between axis and a ray of the tile
    bool any_valid = false;
  };
  Camera camera_;
  cv::Mat rays_;
  int tile_px_ = 8;
  int tiles_x_ = 0, tiles_y_ = 0;
  std::vector<Tile> tiles_;
};

struct RenderedFrame {
  cv::Mat image;      // CV_8UC3 (BGR) or CV_8UC1, noise included
  cv::Mat depth_mm;   // CV_32F ray distance from the camera centre, 0 where nothing was hit
  // CV_32F noise-free linear gray intensity I before clipping (diffuse + specular, vignetted,
  // textured), 0 where nothing was hit. For colour, the intensity whose gray encoding equals
  // cvtColor(BGR2GRAY) of the noise-free image.
  cv::Mat linear;
  cv::Mat normal_cam;  // CV_32FC3 unit surface normal (towards the lumen), camera coords
};

// Per-frame statistics, for benchmarks.
struct RenderStats {
  double field_evaluations_per_pixel = 0.0;  // all evaluations / all pixels
  int hit_pixels = 0;
};

class Phantom {
 public:
  static absl::StatusOr<Phantom> Create(const PhantomOptions& options);

  // Renders one frame seen by a camera at world_from_cam. frame_seed picks the noise (same
  // seeds, same bytes). Fails when the camera is not inside the lumen.
  absl::StatusOr<RenderedFrame> Render(const CameraRays& rays,
                                       const Eigen::Isometry3d& world_from_cam,
                                       uint64_t frame_seed, RenderStats* stats = nullptr) const;
  // Convenience: computes the rays each call.
  absl::StatusOr<RenderedFrame> Render(const Camera& camera, const Eigen::Isometry3d& world_from_cam,
                                       uint64_t frame_seed) const;

  // Ground truth: each fold's ridge ring in world coordinates (points_per_ring points, equal
  // steps of azimuth), circumference = closed polyline length.
  io::FoldSet FoldRings(int points_per_ring = 360) const;
  // The photometric calibration the frames are rendered with (known = true).
  LightCalibration Light() const;

  // The implicit wall function F (mm; < 0 inside the lumen) and its outward unit gradient.
  double Field(const Eigen::Vector3d& point_world) const;
  Eigen::Vector3d OutwardNormal(const Eigen::Vector3d& point_world) const;
  // Wall radius r(s, phi) at a tube position (phi in radians).
  double WallRadius(double s_mm, double phi_rad) const;
  // First intersection of a ray with the wall (distance along the unit direction), or nullopt.
  std::optional<double> Intersect(const Eigen::Vector3d& origin_world,
                                  const Eigen::Vector3d& unit_dir_world) const;

  const Centreline& centreline() const { return centreline_; }
  const std::vector<FoldSpec>& folds() const { return folds_; }
  const PhantomOptions& options() const { return options_; }

 private:
  struct FieldSample;
  struct HitShading;
  struct FoldTerm {  // FoldSpec in the form the field evaluates
    double s_mm, height_mm, inv_half_width, half_width_mm, band_half_mm;
    double tilt_cos, tilt_sin;  // R tan(tilt) (cos az, sin az)
    double asym_cos, asym_sin;  // asymmetry (cos az, sin az)
  };

  Phantom() = default;
  // Create's steps: the field's fold terms (terms_, max_band_half_mm_, max_sweep_mm_), and the
  // Lipschitz bounds of F that the marching steps by (InvalidArgument when the folds and lobes
  // leave too little lumen).
  void BuildFoldTerms();
  absl::Status SetLipschitzBounds();
  // Field at tube coordinates; fills dr/ds, dr/dphi when derivatives is true and the distance
  // in s to the nearest fold band (0 inside one).
  void EvalTube(const TubeCoords& c, bool derivatives, FieldSample* out) const;
  void EvalWorld(const Eigen::Vector3d& p, bool derivatives, FieldSample* out) const;
  Eigen::Vector3d GradientWorld(const Eigen::Vector3d& p, const FieldSample& f) const;
  // Marches one ray from t_start (known to be inside); returns hit distance or -1.
  // Radius of a ball around a sample that lies inside the lumen.
  double FreeRadius(const FieldSample& f) const;
  double March(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_start,
               int* evaluations) const;
  double Texture(double s_mm, double arc_mm, double* vessel) const;
  void RenderTile(const CameraRays& rays, const CameraRays::Tile& tile,
                  const Eigen::Isometry3d& world_from_cam, RenderedFrame* out,
                  cv::Mat* image_linear, int64_t* evaluations) const;
  // RenderTile's steps. The distance (mm) from the camera along the tile's axis up to which the
  // whole cone of its rays is inside the lumen: every ray's march starts there.
  double ConeMarchStart(const CameraRays::Tile& tile, const Eigen::Vector3d& cam,
                        const Eigen::Matrix3d& r_wc, int* evaluations) const;
  // The shading of the wall point p hit along the world ray dir (dir_cam in the camera), lit
  // from light (world, mm).
  HitShading ShadeHit(const Eigen::Vector3d& p, const Eigen::Vector3d& dir,
                      const Eigen::Vector3d& dir_cam, const Eigen::Vector3d& light,
                      int* evaluations) const;
  // Writes the hit's linear radiance into *image_linear at (u, v) (each channel in colour) and
  // returns the pixel's linear gray (colour: its gamma-encoded channels' gray, linearised).
  float StoreRadiance(const HitShading& hit, int u, int v, cv::Mat* image_linear) const;

  PhantomOptions options_;
  Centreline centreline_;
  std::vector<FoldSpec> folds_;
  std::vector<FoldTerm> terms_;  // sorted by s
  double max_band_half_mm_ = 0.0;
  double lipschitz_wall_ = 1.2;
  double lipschitz_fold_ = 4.0;
  double band_kappa_ = 1.05;    // bound on |grad s| (with margin)
  double max_sweep_mm_ = 0.0;   // largest R tan(tilt) of the folds
  double gray_albedo_ = 0.5;
  double lobe_cos3_ = 0.0, lobe_sin3_ = 0.0;  // lobe amplitude * (cos, sin)(3 phase)
  uint64_t texture_seed_ = 0;
  std::vector<double> gamma_table_;  // I^(1/gamma) over sqrt(I)
};

// Round trip through JPEG at the given quality (for in-memory tests of compression).
cv::Mat JpegRoundTrip(const cv::Mat& image, int quality);

}  // namespace haustra::synth
