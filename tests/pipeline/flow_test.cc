// Optical flow (BAM step 5, Eq. 8-9: DIS with variational refinement) on shifted textures.
#include "core/pipeline/flow.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "tests/pipeline/shapes.h"

namespace haustra {
namespace {

using shapes::ConstantFlow;

// ---------------------------------------------------------------- ComputeFlow (Eq. 8-9)

cv::Mat Texture(int w, int h, uint32_t seed) {
  cv::Mat noise(h / 4, w / 4, CV_8UC1);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
  cv::Mat img;
  cv::resize(noise, img, {w, h}, 0, 0, cv::INTER_CUBIC);
  cv::GaussianBlur(img, img, {0, 0}, 1.5);
  return img;
}

cv::Mat Shift(const cv::Mat& img, double dx, double dy) {
  cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, dx, 0, 1, dy);
  cv::Mat out;
  cv::warpAffine(img, out, m, img.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  return out;
}

class FlowTest : public ::testing::TestWithParam<cv::Size> {};

TEST_P(FlowTest, RecoversASubpixelShift) {
  const cv::Size size = GetParam();
  const cv::Mat ref = Texture(size.width, size.height, 7);
  const int side = std::max(size.width, size.height);
  const double scale = static_cast<double>(side) / std::min(side, FlowOptions{}.max_side_px);
  const double dx = 3.4 * scale, dy = -2.3 * scale;
  const cv::Mat tgt = Shift(ref, dx, dy);
  const auto flow = ComputeFlow(ref, tgt, FlowOptions{});
  ASSERT_TRUE(flow.ok()) << flow.status();
  ASSERT_EQ(flow->size(), ref.size());
  ASSERT_EQ(flow->type(), CV_32FC2);
  // Interior, away from the borders that the shift uncovers. Error budget: 0.25 px at the
  // working resolution (FlowOptions::max_side_px), scaled back.
  const cv::Rect inner(size.width / 5, size.height / 5, size.width * 3 / 5, size.height * 3 / 5);
  const cv::Scalar mean = cv::mean((*flow)(inner));
  EXPECT_NEAR(mean[0], dx, 0.25 * scale);
  EXPECT_NEAR(mean[1], dy, 0.25 * scale);
  std::vector<cv::Mat> ch;
  cv::split((*flow)(inner), ch);
  cv::Mat err;
  cv::magnitude(ch[0] - dx, ch[1] - dy, err);
  cv::Mat sorted = err.reshape(1, 1).clone();
  cv::sort(sorted, sorted, cv::SORT_ASCENDING);
  EXPECT_LT(sorted.at<float>(0, sorted.cols * 9 / 10), 0.6 * scale);  // 90th percentile
}

INSTANTIATE_TEST_SUITE_P(Sizes, FlowTest, ::testing::Values(cv::Size(320, 320), cv::Size(960, 720)));

TEST(FlowTest, RejectsMismatchedImages) {
  cv::Mat a(32, 32, CV_8UC1), b(32, 40, CV_8UC1), c(32, 32, CV_8UC3);
  EXPECT_FALSE(ComputeFlow(a, b, {}).ok());
  EXPECT_FALSE(ComputeFlow(a, c, {}).ok());
  // An initial flow of another size or type.
  EXPECT_FALSE(ComputeFlow(a, a, {}, cv::Mat(16, 16, CV_32FC2, cv::Scalar(0, 0))).ok());
  EXPECT_FALSE(ComputeFlow(a, a, {}, cv::Mat(32, 32, CV_32FC1, cv::Scalar(0))).ok());
  FlowOptions bad;
  bad.dis_finest_scale = 9;
  EXPECT_FALSE(ComputeFlow(a, a, bad).ok());
}

TEST(FlowTest, AnInitialFlowNearTheTruthRecoversALargeShift) {
  // 40 px at 320 x 320: beyond what DIS's coarse-to-fine search finds from zero on a fine
  // texture; seeded with the flow of an earlier frame (36 px), it is recovered.
  const cv::Mat ref = Texture(320, 320, 11);
  const cv::Mat tgt = Shift(ref, 40.0, -28.0);
  FlowWorkspace workspace;
  const auto seeded = ComputeFlow(ref, tgt, FlowOptions{}, ConstantFlow({320, 320}, 36.0, -25.0), &workspace);
  ASSERT_TRUE(seeded.ok()) << seeded.status();
  const cv::Rect inner(100, 100, 120, 120);
  const cv::Scalar mean = cv::mean((*seeded)(inner));
  EXPECT_NEAR(mean[0], 40.0, 0.5);
  EXPECT_NEAR(mean[1], -28.0, 0.5);
  // From zero it is not found (the initial flow is what recovers it).
  const auto unseeded = ComputeFlow(ref, tgt, FlowOptions{});
  ASSERT_TRUE(unseeded.ok());
  const cv::Scalar m0 = cv::mean((*unseeded)(inner));
  EXPECT_GT(std::hypot(m0[0] - 40.0, m0[1] + 28.0), 10.0);
}

// The field at its working size, read at input pixels, is what the upsampled field holds.
TEST(FlowField, ReadsTheWorkingFieldAtInputPixels) {
  cv::Mat working(30, 40, CV_32FC2);
  for (int y = 0; y < working.rows; ++y)
    for (int x = 0; x < working.cols; ++x)
      working.at<cv::Vec2f>(y, x) = cv::Vec2f(static_cast<float>(std::sin(0.3 * x) + 0.1 * y),
                                              static_cast<float>(std::cos(0.2 * y) - 0.05 * x));
  const FlowField field(working, cv::Size(160, 120));
  const cv::Mat full = field.AtInputResolution();
  ASSERT_EQ(full.size(), cv::Size(160, 120));
  for (int y = 0; y < full.rows; y += 7) {
    for (int x = 0; x < full.cols; x += 5) {
      const Eigen::Vector2d v = field.At(Eigen::Vector2d(x, y));
      EXPECT_NEAR(v.x(), full.at<cv::Vec2f>(y, x)[0], 1e-3) << x << ", " << y;
      EXPECT_NEAR(v.y(), full.at<cv::Vec2f>(y, x)[1], 1e-3) << x << ", " << y;
    }
  }
  // A field at the input size is read as it is; an empty one is zero.
  const FlowField same(full);
  EXPECT_NEAR(same.At(Eigen::Vector2d(17, 23)).x(), full.at<cv::Vec2f>(23, 17)[0], 1e-9);
  EXPECT_TRUE(FlowField().At(Eigen::Vector2d(3, 4)).isZero());
}

// ComputeFlow is ComputeFlowField at the input resolution.
TEST(FlowTest, ComputeFlowIsTheFieldUpsampled) {
  const cv::Mat ref = Texture(320, 240, 5);
  const cv::Mat tgt = Shift(ref, 3.0, -2.0);
  const auto field = ComputeFlowField(ref, tgt, FlowOptions{}, FlowField());
  const auto full = ComputeFlow(ref, tgt, FlowOptions{});
  ASSERT_TRUE(field.ok() && full.ok());
  EXPECT_LT(field->field.cols, ref.cols);  // the refinement's working size
  EXPECT_EQ(field->input_size, ref.size());
  const cv::Mat upsampled = field->AtInputResolution();
  EXPECT_LT(cv::norm(upsampled, *full, cv::NORM_INF), 1e-4);
}

// ComposeTurn: a zero flow followed by the turn is the turn's displacement, read anywhere.
TEST(FlowTurnTest, ComposeTurnOfAZeroFlowIsTheTurn) {
  const ImageTurn turn{0.1, Eigen::Vector2d(150.0, 110.0)};
  FlowField flow(cv::Mat(60, 80, CV_32FC2, cv::Scalar(0, 0)), cv::Size(320, 240));
  ComposeTurn(turn, &flow);
  for (const Eigen::Vector2d p : {Eigen::Vector2d(10.5, 20.5), Eigen::Vector2d(150, 110),
                                  Eigen::Vector2d(301.5, 233.5)}) {
    const Eigen::Vector2d expected = turn.Apply(p) - p;
    EXPECT_LT((flow.At(p) - expected).norm(), 1e-3) << p.transpose();
  }
  EXPECT_LT((turn.Inverse().Apply(turn.Apply(Eigen::Vector2d(3, 4))) - Eigen::Vector2d(3, 4)).norm(), 1e-12);
}

// A texture turned by 6 deg about a point: computed against the target turned back by 4 deg
// (a roll expected, 2 deg short), the flow is the whole turn, p -> turn(p), in the interior.
TEST(FlowTurnTest, TheTurnBackIsComposedIntoTheFlow) {
  const cv::Mat ref = Texture(320, 320, 11);
  const Eigen::Vector2d centre(159.5, 159.5);
  const double angle = 6.0 * M_PI / 180.0;
  const ImageTurn truth{angle, centre};
  // tgt(turn(p)) = ref(p): the affine map x -> Rot x + turn(0).
  const Eigen::Vector2d origin = truth.Apply(Eigen::Vector2d::Zero());
  const cv::Mat m = (cv::Mat_<double>(2, 3) << std::cos(angle), -std::sin(angle), origin.x(),
                     std::sin(angle), std::cos(angle), origin.y());
  cv::Mat tgt;
  cv::warpAffine(ref, tgt, m, ref.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  const auto flow = ComputeFlowField(ref, tgt, FlowOptions{}, FlowField(), nullptr,
                                     ImageTurn{4.0 * M_PI / 180.0, centre});
  ASSERT_TRUE(flow.ok()) << flow.status();
  auto errors = [&](const FlowField& f) {
    std::vector<double> error;
    for (double y = 60; y <= 260; y += 10) {
      for (double x = 60; x <= 260; x += 10) {
        const Eigen::Vector2d p(x, y);
        if ((p - centre).norm() <= 100.0) error.push_back((f.At(p) - (truth.Apply(p) - p)).norm());
      }
    }
    std::sort(error.begin(), error.end());
    return error;
  };
  // The turn moves these points by up to 10.5 px; the flow of a shifted texture errs by < 0.25.
  const std::vector<double> error = errors(*flow);
  EXPECT_LT(error[error.size() / 2], 0.25);
  EXPECT_LT(error[error.size() * 9 / 10], 0.5);
  // Started from that flow (the whole turn) with another turn back (5 deg): the same.
  const auto again = ComputeFlowField(ref, tgt, FlowOptions{}, *flow, nullptr, ImageTurn{5.0 * M_PI / 180.0, centre});
  ASSERT_TRUE(again.ok()) << again.status();
  const std::vector<double> error_again = errors(*again);
  EXPECT_LT(error_again[error_again.size() / 2], 0.25);
  EXPECT_LT(error_again[error_again.size() * 9 / 10], 0.5);
}

}  // namespace
}  // namespace haustra
