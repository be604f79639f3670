// The single-frame pipeline (the brightness-only baseline) on the rendered phantom.
#include <gtest/gtest.h>

#include "tests/pipeline/phantom_session.h"

namespace haustra {
namespace {

using pipeline_test::PhantomSessionTest;

TEST_F(PhantomSessionTest, SingleFrameModelIsTheReferenceFrame) {
  const eval::EvalReport report = Run("single-frame", "near_light");
  EXPECT_EQ(report.trajectory.frames_reconstructed, 1);
  EXPECT_GE(report.folds.matched, 3);
  EXPECT_GE(report.folds.scored_depth, 2);
  EXPECT_LT(report.folds.depth_error_pct_mean, 13.0);  // reaches 11.3
}

}  // namespace
}  // namespace haustra
