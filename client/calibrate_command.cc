// haustra calibrate: checkerboard views -> camera.yaml (Kannala-Brandt fisheye or pinhole).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <memory>
#include <string>

#include "client/commands.h"
#include "core/calib/calibrate.h"
#include "core/io/camera_yaml.h"

namespace haustra::cli {
namespace {

struct CalibrateArgs {
  std::string images;  // folder or glob
  std::string board = "7x6";
  double square_mm = 2.0;
  std::string model = "kannala_brandt";
  double fov_deg = 0.0;
  bool fix_principal_point = false;
  bool check_cond = false;
  std::string out;
};

int RunCalibrate(const CalibrateArgs& args) {
  calib::CalibrationOptions o;
  int cols = 0, rows = 0;
  char x = 0;
  if (std::sscanf(args.board.c_str(), "%d%c%d", &cols, &x, &rows) != 3 || (x != 'x' && x != 'X')) {
    std::fprintf(stderr, "haustra calibrate: --board must be COLSxROWS inner corners, got \"%s\"\n",
                 args.board.c_str());
    return 2;
  }
  o.detection.board_cols = cols;
  o.detection.board_rows = rows;
  o.square_mm = args.square_mm;
  o.fov_deg = args.fov_deg;
  o.fix_principal_point = args.fix_principal_point;
  o.check_conditioning = args.check_cond;
  const absl::StatusOr<CameraModel> model = ParseCameraModel(args.model);
  if (!model.ok()) {
    std::fprintf(stderr, "haustra calibrate: %s\n", std::string(model.status().message()).c_str());
    return 2;
  }
  o.model = *model;
  if (const absl::Status s = o.Validate(); !s.ok()) {
    std::fprintf(stderr, "haustra calibrate: %s\n", std::string(s.message()).c_str());
    return 2;
  }
  const auto images = calib::ReadCalibrationImages(args.images);
  if (!images.ok()) {
    std::fprintf(stderr, "haustra calibrate: %s\n", std::string(images.status().message()).c_str());
    return 1;
  }
  std::printf("%zu images from %s, board %dx%d inner corners, %.3g mm squares, %s\n",
              images->size(), args.images.c_str(), cols, rows, o.square_mm, args.model.c_str());
  const auto result = calib::CalibrateFisheye(o, *images);
  if (!result.ok()) {
    std::fprintf(stderr, "haustra calibrate: %s\n", std::string(result.status().message()).c_str());
    return 1;
  }
  std::printf("%s", result->Report().c_str());
  if (const absl::Status s = io::WriteCameraYaml(args.out, result->camera); !s.ok()) {
    std::fprintf(stderr, "haustra calibrate: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  std::printf("wrote %s\n", args.out.c_str());
  return 0;
}

}  // namespace

void AddCalibrateCommand(CLI::App& app) {
  auto args = std::make_shared<CalibrateArgs>();
  CLI::App* cmd = app.add_subcommand(
      "calibrate", "Calibrate a camera from checkerboard views and write camera.yaml");
  cmd->add_option("images", args->images, "Folder of views or a glob (\"dir/*.bmp\")")->required();
  cmd->add_option("--board", args->board, "Inner corners COLSxROWS (7x6 = MiroCam)")
      ->capture_default_str();
  cmd->add_option("--square-mm", args->square_mm, "Side of one board square, mm")
      ->capture_default_str();
  cmd->add_option("--model", args->model, "Camera model")
      ->check(CLI::IsMember({"kannala_brandt", "pinhole"}))
      ->capture_default_str();
  cmd->add_option("--fov-deg", args->fov_deg,
                  "Usable field of view written to camera.yaml (0 = none: the model's own)")
      ->capture_default_str();
  cmd->add_flag("--fix-principal-point", args->fix_principal_point,
                "Keep the principal point at the image centre");
  cmd->add_flag(
      "--check-cond", args->check_cond,
      "kannala_brandt: CALIB_CHECK_COND (drop the views the solver finds ill-conditioned)");
  cmd->add_option("--out", args->out, "camera.yaml to write")->required();
  cmd->callback([args]() {
    const int code = RunCalibrate(*args);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace haustra::cli
