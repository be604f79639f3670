#include "core/common/geometry.h"

#include <algorithm>
#include <cmath>

#include <Eigen/SVD>

namespace haustra {

Eigen::Isometry3d MakeIsometry(const Eigen::Vector3d& rotation_vector_rad,
                               const Eigen::Vector3d& translation) {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  const double angle = rotation_vector_rad.norm();
  if (angle > 0) t.linear() = Eigen::AngleAxisd(angle, rotation_vector_rad / angle).toRotationMatrix();
  t.translation() = translation;
  return t;
}

Eigen::Vector3d RotationVector(const Eigen::Matrix3d& rotation) {
  const Eigen::AngleAxisd aa(rotation);
  return aa.axis() * aa.angle();
}

double RotationAngleDeg(const Eigen::Matrix3d& rotation) {
  return Eigen::AngleAxisd(rotation).angle() * 180.0 / M_PI;
}

double TwistAboutZRad(const Eigen::Matrix3d& rotation) {
  const Eigen::Quaterniond q(rotation);
  return 2.0 * std::atan2(q.z(), q.w());
}

Eigen::Matrix3d RotationBetweenRays(const Points3d& a, const Points3d& b) {
  const size_t n = std::min(a.size(), b.size());
  if (n < 2) return Eigen::Matrix3d::Identity();
  Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < n; ++i) h += a[i].normalized() * b[i].normalized().transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0.0 ? -1.0 : 1.0;
  return svd.matrixU() * d * svd.matrixV().transpose();
}

double PolylineLength(const Points3d& points, bool closed) {
  if (points.size() < 2) return 0.0;
  double len = 0.0;
  for (size_t i = 1; i < points.size(); ++i) len += (points[i] - points[i - 1]).norm();
  if (closed) len += (points.front() - points.back()).norm();
  return len;
}

Points3d ResamplePolyline(const Points3d& points, int n, bool closed) {
  Points3d out;
  if (points.empty() || n <= 0) return out;
  if (points.size() == 1) return Points3d(n, points[0]);
  Points3d pts = points;
  if (closed) pts.push_back(points.front());
  std::vector<double> cum(pts.size(), 0.0);
  for (size_t i = 1; i < pts.size(); ++i) cum[i] = cum[i - 1] + (pts[i] - pts[i - 1]).norm();
  const double total = cum.back();
  if (total <= 0) return Points3d(n, points[0]);
  out.reserve(n);
  // Closed: n samples over [0, total) ; open: n samples over [0, total].
  const double step = closed ? total / n : (n > 1 ? total / (n - 1) : 0.0);
  size_t seg = 1;
  for (int k = 0; k < n; ++k) {
    const double s = std::min(k * step, total);
    while (seg + 1 < cum.size() && cum[seg] < s) ++seg;
    const double len = cum[seg] - cum[seg - 1];
    const double a = len > 0 ? (s - cum[seg - 1]) / len : 0.0;
    out.push_back(pts[seg - 1] + a * (pts[seg] - pts[seg - 1]));
  }
  return out;
}

Eigen::Vector3d ArcLengthCentroid(const Points3d& points, bool closed, int n) {
  const Points3d r = ResamplePolyline(points, n, closed);
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& p : r) c += p;
  return r.empty() ? c : Eigen::Vector3d(c / static_cast<double>(r.size()));
}

Points3d Transform(const Eigen::Isometry3d& b_from_a, const Points3d& points_in_a) {
  Points3d out;
  out.reserve(points_in_a.size());
  for (const auto& p : points_in_a) out.push_back(b_from_a * p);
  return out;
}

}  // namespace haustra
