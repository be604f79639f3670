// Small geometric helpers shared by the core: rigid transforms, rotation vectors, polylines.
// Transforms are named a_from_b: they map points in frame b into frame a.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace haustra {

using Points3d = std::vector<Eigen::Vector3d>;

// Rigid transform from a rotation vector (axis * angle, radians) and a translation.
Eigen::Isometry3d MakeIsometry(const Eigen::Vector3d& rotation_vector_rad,
                               const Eigen::Vector3d& translation);

// The rotation vector (axis * angle, radians, angle in [0, pi]) of a rotation matrix.
Eigen::Vector3d RotationVector(const Eigen::Matrix3d& rotation);

// Angle of a rotation in degrees.
double RotationAngleDeg(const Eigen::Matrix3d& rotation);

// The angle (radians, (-pi, pi]) of a rotation about the z axis (a camera's optical axis: its
// roll): the twist of its quaternion about z, the rest being a turn of the axis itself.
double TwistAboutZRad(const Eigen::Matrix3d& rotation);

// The rotation a_from_b that best turns the directions b_i onto a_i (least sum of |a_i - R b_i|^2
// over the normalised vectors: Wahba's problem, solved by the SVD of sum a_i b_i^T with the
// determinant kept at +1). The identity for fewer than 2 pairs.
Eigen::Matrix3d RotationBetweenRays(const Points3d& a, const Points3d& b);

// Length of a polyline; closed adds the segment from the last point back to the first.
double PolylineLength(const Points3d& points, bool closed);

// Resamples a polyline to n points spaced uniformly by arc length (closed: around the loop).
Points3d ResamplePolyline(const Points3d& points, int n, bool closed);

// Centroid of a polyline taken over its uniform arc-length resampling (n points).
Eigen::Vector3d ArcLengthCentroid(const Points3d& points, bool closed, int n = 256);

// Applies a transform to every point.
Points3d Transform(const Eigen::Isometry3d& b_from_a, const Points3d& points_in_a);

}  // namespace haustra
