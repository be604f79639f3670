#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "core/common/geometry.h"
#include "core/io/lumen_csv.h"
#include "core/io/sequence_reader.h"
#include "core/io/sequence_writer.h"
#include "tests/io/io_test_util.h"

namespace haustra::io {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using namespace ::haustra::io::testing;  // NOLINT(build/namespaces)

// ---- whole sequences -----------------------------------------------------------------

// Writes a 3-frame sequence with poses, depth, folds, light and a masked KB camera.
std::string WriteSmallSequence(const std::string& name, const std::string& ext = ".png") {
  const std::string dir = FreshDir(name);
  SequenceInfo info;
  info.name = "small";
  info.fps = 10.0;
  info.source = "io_test";
  SequenceWriter::Options opts;
  opts.frame_extension = ext;
  absl::StatusOr<SequenceWriter> w = SequenceWriter::Create(dir, KbCamera(true), info, opts);
  EXPECT_TRUE(w.ok()) << w.status();
  for (int i = 0; i < 3; ++i) {
    cv::Mat image(48, 64, CV_8UC3, cv::Scalar(10 * i, 20 * i, 30 * i + 5));
    cv::Mat depth(48, 64, CV_32F, cv::Scalar(12.34f + i));
    depth.at<float>(0, 0) = 0.0f;  // unknown
    EXPECT_TRUE(
        w->AddFrame(image, 0.25 * i,
                    MakeIsometry(Eigen::Vector3d(0, 0.1 * i, 0), Eigen::Vector3d(0, 0, 2.0 * i)),
                    depth)
            .ok());
  }
  LightCalibration light;
  light.c = 77.0;
  EXPECT_TRUE(w->SetLight(light).ok());
  FoldSet folds;
  FoldRing f;
  f.points_world_mm = Circle(15.0, 40.0, 32);
  f.closed = true;
  f.circumference_mm = PolylineLength(f.points_world_mm, true);
  folds.folds = {f};
  EXPECT_TRUE(w->SetGtFolds(folds).ok());
  EXPECT_TRUE(w->Finish().ok());
  return dir;
}

TEST(Sequence, WriteThenReadWithDepth) {
  const std::string dir = WriteSmallSequence("seq");
  absl::StatusOr<Sequence> seq = ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  EXPECT_EQ(seq->info.name, "small");
  EXPECT_DOUBLE_EQ(seq->info.fps, 10.0);
  EXPECT_EQ(seq->info.source, "io_test");
  ASSERT_EQ(seq->frames.size(), 3u);
  EXPECT_EQ(seq->frames[1].file, "frames/000001.png");
  EXPECT_DOUBLE_EQ(seq->frames[2].timestamp_s, 0.5);  // from frames.csv, not index / fps
  EXPECT_FALSE(seq->camera.mask().empty());
  ASSERT_TRUE(seq->light.has_value());
  EXPECT_DOUBLE_EQ(seq->light->c, 77.0);
  ASSERT_TRUE(seq->gt_poses.has_value());
  ASSERT_EQ(seq->gt_poses->size(), 3u);
  EXPECT_NEAR((*seq->gt_poses)[2].world_from_cam.translation().z(), 4.0, 1e-12);
  EXPECT_NEAR(RotationVector((*seq->gt_poses)[2].world_from_cam.rotation()).y(), 0.2, 1e-12);
  ASSERT_TRUE(seq->gt_folds.has_value());
  EXPECT_EQ(seq->gt_folds->folds[0].points_world_mm.size(), 32u);
  EXPECT_TRUE(seq->has_gt_depth);

  absl::StatusOr<cv::Mat> image = ReadFrame(*seq, 2);
  ASSERT_TRUE(image.ok()) << image.status();
  EXPECT_EQ(image->type(), CV_8UC3);
  EXPECT_EQ(image->at<cv::Vec3b>(10, 10), cv::Vec3b(20, 40, 65));
  absl::StatusOr<cv::Mat> depth = ReadGtDepth(*seq, 1);
  ASSERT_TRUE(depth.ok()) << depth.status();
  EXPECT_EQ(depth->type(), CV_32FC1);
  EXPECT_NEAR(depth->at<float>(5, 5), 13.34f, 0.005f);  // 1/100 mm quantisation
  EXPECT_EQ(depth->at<float>(0, 0), 0.0f);
  EXPECT_EQ(ReadFrame(*seq, 3).status().code(), absl::StatusCode::kOutOfRange);
}

TEST(Sequence, JpegFramesAndTimestampsFromFps) {
  const std::string dir = WriteSmallSequence("jpg", ".jpg");
  fs::remove(dir + "/frames.csv");
  absl::StatusOr<Sequence> seq = ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  ASSERT_EQ(seq->frames.size(), 3u);
  EXPECT_EQ(seq->frames[0].file, "frames/000000.jpg");
  EXPECT_DOUBLE_EQ(seq->frames[2].timestamp_s, 0.2);  // index / fps, fps = 10
  absl::StatusOr<cv::Mat> image = ReadFrame(*seq, 1);
  ASSERT_TRUE(image.ok()) << image.status();
  EXPECT_NEAR(image->at<cv::Vec3b>(20, 20)[2], 35, 3);  // lossy
}

TEST(Sequence, MinimalFolderWithGrayAndBgraFrames) {
  const std::string dir = FreshDir("min");
  WriteFile(dir + "/camera.yaml",
            "%YAML:1.0\n---\nmodel: pinhole\nimage_width: 8\nimage_height: 6\n"
            "K: [ 10., 0., 3.5, 0., 10., 2.5, 0., 0., 1. ]\nD: [ 0., 0., 0., 0. ]\n");
  fs::create_directories(dir + "/frames");
  cv::imwrite(dir + "/frames/b.png", cv::Mat(6, 8, CV_8UC4, cv::Scalar(1, 2, 3, 255)));
  cv::imwrite(dir + "/frames/a.png", cv::Mat(6, 8, CV_8UC1, cv::Scalar(9)));
  WriteFile(dir + "/frames/notes.txt", "not a frame");
  absl::StatusOr<Sequence> seq = ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  ASSERT_EQ(seq->frames.size(), 2u);
  EXPECT_EQ(seq->frames[0].file, "frames/a.png");     // file name order
  EXPECT_DOUBLE_EQ(seq->frames[1].timestamp_s, 0.2);  // default fps 5
  EXPECT_FALSE(seq->gt_poses.has_value());
  EXPECT_FALSE(seq->light.has_value());
  EXPECT_FALSE(seq->has_gt_depth);
  absl::StatusOr<cv::Mat> gray = ReadFrame(*seq, 0);
  ASSERT_TRUE(gray.ok()) << gray.status();
  EXPECT_EQ(gray->type(), CV_8UC1);
  absl::StatusOr<cv::Mat> bgr = ReadFrame(*seq, 1);
  ASSERT_TRUE(bgr.ok()) << bgr.status();
  EXPECT_EQ(bgr->type(), CV_8UC3);
  EXPECT_EQ(bgr->at<cv::Vec3b>(0, 0), cv::Vec3b(1, 2, 3));
}

// ---- broken sequences: each error names the file -------------------------------------

void ExpectError(const absl::Status& status, const std::string& file, const std::string& what) {
  ASSERT_FALSE(status.ok()) << "expected an error about " << file;
  EXPECT_THAT(std::string(status.message()), HasSubstr(file));
  EXPECT_THAT(std::string(status.message()), HasSubstr(what));
}

TEST(BrokenSequence, MissingCameraYaml) {
  const std::string dir = WriteSmallSequence("s");
  fs::remove(dir + "/camera.yaml");
  ExpectError(ReadSequence(dir).status(), "camera.yaml", "missing");
}

TEST(BrokenSequence, BadYaml) {
  const std::string dir = WriteSmallSequence("s");
  WriteFile(dir + "/camera.yaml", "%YAML:1.0\n---\nmodel: [pinhole\n  image_width: : :\n");
  ExpectError(ReadSequence(dir).status(), "camera.yaml", "");
}

TEST(BrokenSequence, MissingKey) {
  const std::string dir = WriteSmallSequence("s");
  WriteFile(dir + "/camera.yaml",
            "%YAML:1.0\n---\nmodel: pinhole\nimage_width: 64\nimage_height: 48\n"
            "D: [ 0., 0., 0., 0. ]\n");
  ExpectError(ReadSequence(dir).status(), "camera.yaml", "\"K\"");
}

TEST(BrokenSequence, UnknownModelAndWrongDistortionCount) {
  const std::string dir = WriteSmallSequence("s");
  WriteFile(dir + "/camera.yaml",
            "%YAML:1.0\n---\nmodel: orthographic\nimage_width: 64\nimage_height: 48\n"
            "K: [ 10., 0., 3.5, 0., 10., 2.5, 0., 0., 1. ]\nD: [ 0., 0., 0., 0. ]\n");
  ExpectError(ReadSequence(dir).status(), "camera.yaml", "orthographic");
  WriteFile(dir + "/camera.yaml",
            "%YAML:1.0\n---\nmodel: kannala_brandt\nimage_width: 64\nimage_height: 48\n"
            "K: [ 10., 0., 3.5, 0., 10., 2.5, 0., 0., 1. ]\nD: [ 0., 0., 0., 0., 0. ]\n");
  ExpectError(ReadSequence(dir).status(), "camera.yaml", "4 values");
}

TEST(BrokenSequence, NoFrames) {
  const std::string dir = WriteSmallSequence("s");
  for (const auto& e : fs::directory_iterator(dir + "/frames")) fs::remove(e.path());
  ExpectError(ReadSequence(dir).status(), "frames", "no frames");
  fs::remove_all(dir + "/frames");
  ExpectError(ReadSequence(dir).status(), "frames", "missing");
}

TEST(BrokenSequence, UnreadableFrame) {
  const std::string dir = WriteSmallSequence("s");
  WriteFile(dir + "/frames/000001.png", "this is not a png");
  absl::StatusOr<Sequence> seq = ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();  // frames are decoded on demand
  ExpectError(ReadFrame(*seq, 1).status(), "000001.png", "unreadable");
}

TEST(BrokenSequence, FrameOfWrongSizeOrDepth) {
  const std::string dir = WriteSmallSequence("s");
  cv::imwrite(dir + "/frames/000001.png", cv::Mat(10, 10, CV_8UC3, cv::Scalar(0)));
  cv::imwrite(dir + "/frames/000002.png", cv::Mat(48, 64, CV_16UC1, cv::Scalar(1000)));
  absl::StatusOr<Sequence> seq = ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  ExpectError(ReadFrame(*seq, 1).status(), "000001.png", "10 x 10");
  ExpectError(ReadFrame(*seq, 2).status(), "000002.png", "16-bit");
}

TEST(BrokenSequence, PoseCountMismatch) {
  const std::string dir = WriteSmallSequence("s");
  WriteFile(dir + "/gt/poses.txt", "0 0 0 0 0 0 0 1\n0.25 0 0 0 0 0 0 1\n");
  ExpectError(ReadSequence(dir).status(), "poses.txt", "2 poses");
}

TEST(BrokenSequence, MalformedTumLine) {
  const std::string dir = WriteSmallSequence("s");
  WriteFile(dir + "/gt/poses.txt", "0 0 0 0 0 0 0 1\n0.25 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 1\n");
  ExpectError(ReadSequence(dir).status(), "poses.txt", "line 3");
}

TEST(BrokenSequence, BadFoldsJson) {
  const std::string dir = WriteSmallSequence("s");
  WriteFile(dir + "/gt/folds.json", "{ \"folds\": [ ");
  ExpectError(ReadSequence(dir).status(), "folds.json", "bad JSON");
}

TEST(Sequence, LumenTruthIsRead) {
  const std::string dir = WriteSmallSequence("s");
  EXPECT_FALSE(ReadSequence(dir)->gt_lumen.has_value());
  ASSERT_TRUE(WriteLumenCsv(dir + "/gt/lumen.csv",
                            {LumenTruth{0, Eigen::Vector2d(30.5, 22.0), true, 150.0},
                             LumenTruth{2, Eigen::Vector2d(31.0, 23.0), false, 150.0}})
                  .ok());
  absl::StatusOr<Sequence> seq = ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  ASSERT_TRUE(seq->gt_lumen.has_value());
  ASSERT_EQ(seq->gt_lumen->size(), 2u);
  EXPECT_EQ((*seq->gt_lumen)[1].index, 2);
  EXPECT_DOUBLE_EQ((*seq->gt_lumen)[0].centre_px.x(), 30.5);
}

TEST(BrokenSequence, BadLumenCsv) {
  const std::string dir = WriteSmallSequence("s");
  WriteFile(dir + "/gt/lumen.csv", "index,u_px,v_px,in_view,ahead_mm\n0,1,2,1,150\n1,2,3\n");
  ExpectError(ReadSequence(dir).status(), "lumen.csv", "line 3");
  WriteFile(dir + "/gt/lumen.csv", "index,u_px,v_px,in_view,ahead_mm\n3,1,2,1,150\n");
  ExpectError(ReadSequence(dir).status(), "lumen.csv", "frame index 3 but the sequence has 3");
}

TEST(BrokenSequence, MaskOfWrongSize) {
  const std::string dir = WriteSmallSequence("s");
  cv::imwrite(dir + "/mask.png", CircleMask(32, 24, 10));
  ExpectError(ReadSequence(dir).status(), "mask.png", "32 x 24");
}

TEST(BrokenSequence, MissingMaskFile) {
  const std::string dir = WriteSmallSequence("s");
  fs::remove(dir + "/mask.png");
  ExpectError(ReadSequence(dir).status(), "mask.png", "not found");
}

TEST(BrokenSequence, FramesCsvDisagreesWithFolder) {
  const std::string dir = WriteSmallSequence("s");
  WriteFile(dir + "/frames.csv", "index,timestamp_s,file\n0,0,frames/000000.png\n");
  ExpectError(ReadSequence(dir).status(), "frames.csv", "lists 1 frames");
  WriteFile(dir + "/frames.csv",
            "index,timestamp_s,file\n0,0,000000.png\n1,0.5,000001.png\n2,0.4,000002.png\n");
  ExpectError(ReadSequence(dir).status(), "frames.csv", "does not increase");
  WriteFile(dir + "/frames.csv",
            "index,timestamp_s,file\n0,0,000000.png\n1,0.5,000001.png\n2,x,000002.png\n");
  ExpectError(ReadSequence(dir).status(), "frames.csv line 4", "bad timestamp");
}

TEST(BrokenSequence, BadSequenceYamlAndLight) {
  std::string dir = WriteSmallSequence("s");
  WriteFile(dir + "/sequence.yaml", "%YAML:1.0\n---\nfps: -3\n");
  ExpectError(ReadSequence(dir).status(), "sequence.yaml", "fps");
  dir = WriteSmallSequence("t");
  WriteFile(dir + "/light.yaml", "%YAML:1.0\n---\nC: 5\nlight_offset_mm: [1, 2]\n");
  ExpectError(ReadSequence(dir).status(), "light.yaml", "3 numbers");
}

TEST(SequenceWriter, RejectsBadInput) {
  const std::string dir = FreshDir("w");
  SequenceWriter::Options bad;
  bad.frame_extension = ".bmp";
  EXPECT_FALSE(SequenceWriter::Create(dir, KbCamera(false), SequenceInfo{}, bad).ok());
  absl::StatusOr<SequenceWriter> w =
      SequenceWriter::Create(dir, KbCamera(false), SequenceInfo{}, SequenceWriter::Options{});
  ASSERT_TRUE(w.ok()) << w.status();
  EXPECT_FALSE(w->AddFrame(cv::Mat(10, 10, CV_8UC3), 0.0).ok());  // wrong size
  ASSERT_TRUE(w->AddFrame(cv::Mat(48, 64, CV_8UC1, cv::Scalar(3)), 0.0).ok());
  EXPECT_FALSE(w->AddFrame(cv::Mat(48, 64, CV_8UC1), 0.0).ok());  // timestamp repeats
  EXPECT_FALSE(w->AddFrame(cv::Mat(48, 64, CV_8UC1), 0.1, Eigen::Isometry3d::Identity()).ok());
  ASSERT_TRUE(w->Finish().ok());
  EXPECT_FALSE(fs::exists(dir + "/gt/poses.txt"));
  // A second writer into the same folder would mix frames.
  EXPECT_EQ(SequenceWriter::Create(dir, KbCamera(false), SequenceInfo{}, SequenceWriter::Options{})
                .status()
                .code(),
            absl::StatusCode::kAlreadyExists);
}

// ---- the shared real sequences -------------------------------------------------------

std::string SharedSequence(const std::string& name) {
  return std::string(HAUSTRA_SHARED_DATA_DIR) + "/real/" + name;
}

TEST(SharedData, SimCol3d10) {
  const std::string dir = SharedSequence("simcol3d-10");
  if (!fs::exists(dir + "/camera.yaml")) GTEST_SKIP() << "shared data not found at " << dir;
  absl::StatusOr<Sequence> seq = ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  EXPECT_EQ(seq->info.name, "simcol3d-S1-0-9");
  EXPECT_DOUBLE_EQ(seq->info.fps, 30.0);
  ASSERT_EQ(seq->frames.size(), 10u);
  EXPECT_NEAR(seq->frames[9].timestamp_s, 9.0 / 30.0, 1e-12);
  EXPECT_EQ(seq->camera.model(), CameraModel::kPinhole);
  EXPECT_EQ(seq->camera.width_px(), 475);
  EXPECT_EQ(seq->camera.height_px(), 475);
  EXPECT_DOUBLE_EQ(seq->camera.fx_px(), 227.60416);
  EXPECT_DOUBLE_EQ(seq->camera.fy_px(), 227.60416);
  EXPECT_DOUBLE_EQ(seq->camera.cx_px(), 237.5);
  EXPECT_DOUBLE_EQ(seq->camera.cy_px(), 237.5);
  EXPECT_TRUE(seq->camera.mask().empty());
  ASSERT_TRUE(seq->gt_poses.has_value());
  ASSERT_EQ(seq->gt_poses->size(), 10u);
  EXPECT_NEAR((*seq->gt_poses)[0].world_from_cam.translation().x(), -305.0459, 1e-9);
  // GT poses should agree with the frame timestamps (GT stamps are rounded to 1 us).
  for (size_t i = 0; i < 10; ++i) {
    EXPECT_NEAR((*seq->gt_poses)[i].timestamp_s, seq->frames[i].timestamp_s, 1e-5);
  }
  // Frame-to-frame motion of a slow capsule: ~1.4 mm per step, far below 10 mm.
  const double step_mm = ((*seq->gt_poses)[1].world_from_cam.translation() -
                          (*seq->gt_poses)[0].world_from_cam.translation())
                             .norm();
  EXPECT_GT(step_mm, 0.1);
  EXPECT_LT(step_mm, 10.0);
  absl::StatusOr<cv::Mat> frame = ReadFrame(*seq, 0);
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_EQ(frame->type(), CV_8UC3);
  ASSERT_TRUE(seq->has_gt_depth);
  absl::StatusOr<cv::Mat> depth = ReadGtDepth(*seq, 0);
  ASSERT_TRUE(depth.ok()) << depth.status();
  double min_mm, max_mm;
  cv::minMaxLoc(*depth, &min_mm, &max_mm, nullptr, nullptr, *depth > 0);
  // SimCol3D depth spans 0-20 cm; a colon seen from inside is between ~1 mm and 200 mm.
  EXPECT_GT(min_mm, 1.0);
  EXPECT_LT(max_mm, 210.0);
  EXPECT_GT(cv::countNonZero(*depth > 0), 0.9 * depth->total());
}

TEST(SharedData, SinusEndoscopy35) {
  const std::string dir = SharedSequence("sinus-endoscopy-35");
  if (!fs::exists(dir + "/camera.yaml")) GTEST_SKIP() << "shared data not found at " << dir;
  absl::StatusOr<Sequence> seq = ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  EXPECT_EQ(seq->camera.width_px(), 1920);
  EXPECT_EQ(seq->camera.height_px(), 1080);
  EXPECT_DOUBLE_EQ(seq->camera.fx_px(), 677.171);
  EXPECT_DOUBLE_EQ(seq->camera.cx_px(), 872.127);
  EXPECT_DOUBLE_EQ(seq->camera.cy_px(), 471.918);
  EXPECT_DOUBLE_EQ(seq->info.fps, 30.0);
  ASSERT_FALSE(seq->camera.mask().empty());
  // A circular valid area around the principal point; the corners are outside.
  EXPECT_NE(seq->camera.mask().at<uint8_t>(472, 872), 0);
  EXPECT_EQ(seq->camera.mask().at<uint8_t>(0, 0), 0);
  EXPECT_FALSE(seq->camera.IsValidPixel(Eigen::Vector2d(1919, 1079)));
  EXPECT_TRUE(seq->camera.IsValidPixel(Eigen::Vector2d(872, 472)));
  EXPECT_FALSE(seq->gt_poses.has_value());  // extra/ SfM poses are not ground truth
  EXPECT_FALSE(seq->has_gt_depth);
  // 35 recorded frames. The folder as shipped also holds frames/000035.jpg, a binary gray
  // JPEG (a validity mask, though not the one in mask.png), not a frame; the format reads it
  // as frame 35.
  ASSERT_TRUE(seq->frames.size() == 35u || seq->frames.size() == 36u) << seq->frames.size();
  for (int i : {0, 34}) {
    absl::StatusOr<cv::Mat> frame = ReadFrame(*seq, i);
    ASSERT_TRUE(frame.ok()) << frame.status();
    EXPECT_EQ(frame->type(), CV_8UC3);
  }
  if (seq->frames.size() == 36u) {
    absl::StatusOr<cv::Mat> stray = ReadFrame(*seq, 35);
    ASSERT_TRUE(stray.ok()) << stray.status();
    EXPECT_EQ(stray->type(), CV_8UC1);
    // Binary: nearly every pixel black or white, unlike any endoscope frame.
    const int extreme = cv::countNonZero(*stray < 10) + cv::countNonZero(*stray > 245);
    EXPECT_GT(extreme, 0.98 * stray->total());
  }
}

}  // namespace
}  // namespace haustra::io
