#include "core/synth/trajectory.h"

#include <cmath>
#include <random>

#include "absl/strings/str_cat.h"
#include "core/common/geometry.h"

namespace haustra::synth {
namespace {

constexpr double kPi = 3.14159265358979323846;

// A smooth random signal in [-1, 1]: three sinusoids of random frequency and phase.
class Wobble {
 public:
  explicit Wobble(std::mt19937_64& rng) {
    std::uniform_real_distribution<double> freq(0.5, 3.0), phase(0.0, 2.0 * kPi);
    for (int i = 0; i < 3; ++i) {
      freq_[i] = freq(rng) * (i + 1);
      phase_[i] = phase(rng);
    }
  }
  // u in [0, 1] over the sequence.
  double operator()(double u) const {
    double v = 0.0;
    for (int i = 0; i < 3; ++i) v += std::sin(2.0 * kPi * freq_[i] * u + phase_[i]) / (i + 1);
    return v / (1.0 + 0.5 + 1.0 / 3.0);
  }

 private:
  double freq_[3], phase_[3];
};

}  // namespace

int TrajectoryOptions::NumFrames() const {
  if (num_frames > 0) return num_frames;
  return motion == "long" ? 200 : 50;
}

absl::Status TrajectoryOptions::Validate() const {
  if (motion != "1" && motion != "2" && motion != "3" && motion != "4" && motion != "custom" &&
      motion != "long") {
    return absl::InvalidArgumentError(
        absl::StrCat("unknown motion \"", motion, "\" (expected 1, 2, 3, 4, custom or long)"));
  }
  if (num_frames < 0 || num_frames > 100000) {
    return absl::InvalidArgumentError("num_frames must be in [0, 100000] (0 = default)");
  }
  if (NumFrames() < 2) return absl::InvalidArgumentError("a trajectory needs at least 2 frames");
  if (!(fps > 0.0) || !std::isfinite(fps)) return absl::InvalidArgumentError("fps must be > 0");
  if (!rotation_deg.allFinite() || !translation_mm.allFinite() || !start_offset_mm.allFinite() ||
      !start_rotation_deg.allFinite() || !std::isfinite(start_s_mm)) {
    return absl::InvalidArgumentError("trajectory: non-finite pose value");
  }
  if (rotation_deg.norm() >= 180.0 || start_rotation_deg.norm() >= 180.0) {
    return absl::InvalidArgumentError("rotations must be below 180 deg");
  }
  if (!(long_distance_mm >= 0.0) || !std::isfinite(long_distance_mm)) {
    return absl::InvalidArgumentError("long_distance_mm must be >= 0");
  }
  if (!(tremor_rotation_deg >= 0.0 && tremor_rotation_deg <= 20.0) ||
      !(tremor_translation_mm >= 0.0 && tremor_translation_mm <= 10.0) ||
      !std::isfinite(long_roll_deg)) {
    return absl::InvalidArgumentError(
        "tremor_rotation_deg must be in [0, 20], tremor_translation_mm in [0, 10]");
  }
  return absl::OkStatus();
}

absl::Status PaperMotion(const std::string& motion, Eigen::Vector3d* rotation_deg,
                         Eigen::Vector3d* translation_mm) {
  // Rotation vectors (x = pitch, y = yaw, z = roll), deg; forward translation along z, mm.
  if (motion == "1") {
    *rotation_deg = {0.0, 2.0, 0.0};
    *translation_mm = {0.0, 0.0, 5.0};
  } else if (motion == "2") {
    *rotation_deg = {2.0, 0.0, 0.0};
    *translation_mm = {0.0, 0.0, 10.0};
  } else if (motion == "3") {
    *rotation_deg = {1.0, 2.0, 0.0};
    *translation_mm = {0.0, 0.0, 5.0};
  } else if (motion == "4") {
    *rotation_deg = {2.0, 1.0, 0.0};
    *translation_mm = {0.0, 0.0, 10.0};
  } else {
    return absl::InvalidArgumentError(absl::StrCat("\"", motion, "\" is not a paper motion"));
  }
  return absl::OkStatus();
}

absl::StatusOr<Trajectory> MakeTrajectory(const TrajectoryOptions& options,
                                          const Centreline& centreline) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  const int n = options.NumFrames();
  Trajectory traj;
  traj.world_from_cam.reserve(n);
  for (int i = 0; i < n; ++i) traj.timestamps_s.push_back(i / options.fps);

  auto section_pose = [&](double s_mm, const Eigen::Vector2d& offset_mm) {
    Eigen::Isometry3d pose = centreline.FrameAt(s_mm);
    pose.translation() += pose.linear() * Eigen::Vector3d(offset_mm.x(), offset_mm.y(), 0.0);
    return pose;
  };
  const Eigen::Isometry3d start_turn =
      MakeIsometry(options.start_rotation_deg * kPi / 180.0, Eigen::Vector3d::Zero());

  if (options.motion != "long") {
    Eigen::Vector3d rotation_deg = options.rotation_deg, translation_mm = options.translation_mm;
    if (options.motion != "custom") {
      if (absl::Status s = PaperMotion(options.motion, &rotation_deg, &translation_mm); !s.ok()) {
        return s;
      }
    }
    const Eigen::Isometry3d world_from_cam0 =
        section_pose(options.start_s_mm, options.start_offset_mm) * start_turn;
    for (int i = 0; i < n; ++i) {
      const double u = static_cast<double>(i) / (n - 1);
      traj.world_from_cam.push_back(
          world_from_cam0 * MakeIsometry(u * rotation_deg * kPi / 180.0, u * translation_mm));
    }
    return traj;
  }

  std::mt19937_64 rng(options.seed * 0x9E3779B97F4A7C15ull + 0x10E6ull);
  Wobble wx(rng), wy(rng), rx(rng), ry(rng), rz(rng);
  for (int i = 0; i < n; ++i) {
    const double u = static_cast<double>(i) / (n - 1);
    const double s = options.start_s_mm + options.long_distance_mm * 0.5 * (1.0 - std::cos(2.0 * kPi * u));
    const Eigen::Vector2d offset =
        options.start_offset_mm + options.tremor_translation_mm * Eigen::Vector2d(wx(u), wy(u));
    const Eigen::Vector3d tremor_deg =
        options.tremor_rotation_deg * Eigen::Vector3d(rx(u), ry(u), rz(u)) +
        Eigen::Vector3d(0.0, 0.0, options.long_roll_deg * u);
    traj.world_from_cam.push_back(section_pose(s, offset) * start_turn *
                                  MakeIsometry(tremor_deg * kPi / 180.0, Eigen::Vector3d::Zero()));
  }
  return traj;
}

}  // namespace haustra::synth
