// `billetmark marks`: the chalk marks of the static 2D-camera calibration found in a 2D camera's
// frames, before and after the robot made them, with each mark's x_2d as the controller maps a
// column (the scenario's camera geometry). Their x_2d and the robot's contact points make the
// rows of `calibrate --mt-pairs`.
#include <opencv2/imgcodecs.hpp>

#include <iomanip>
#include <iostream>
#include <memory>

#include "cli_error.hpp"
#include "commands.hpp"
#include "json_out.hpp"
#include "pipeline/marks.hpp"
#include "scenarios/scenario.hpp"
#include "trial.hpp"

namespace billetmark::app {

namespace {

struct MarksOptions {
  std::string scenario;
  std::vector<std::string> sets;
  std::string face = "A";
  std::string before, after;
  pipeline::MarkFinderConfig finder;
  bool json = false;
};

cv::Mat readFrame(const std::string& path) {
  cv::Mat m = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (m.empty()) throw CliError(path + ": cannot read the image");
  if (m.channels() != 1 || (m.depth() != CV_8U && m.depth() != CV_16U))
    throw CliError(path + ": not an 8- or 16-bit grey image (a 2D camera's frame)");
  return m;
}

int marksCommand(const MarksOptions& o) {
  if (o.face != "A" && o.face != "B") throw CliError("--face must be A or B, not " + o.face);
  if (const std::string why = o.finder.validate(); !why.empty()) throw CliError("marks: " + why);
  const scenarios::Scenario sc = scenarios::loadScenario(o.scenario, o.sets);
  const TrialSpec spec = scenarioTrialSpec(sc);
  if (const std::string err = spec.validate(); !err.empty()) throw CliError(sc.origin + ": " + err);
  const line::ControllerConfig cc = trialControllerConfig(spec, CalibrationOutcome{});
  const pipeline::DetectionCameraConfig& cam = o.face == "A" ? cc.camera_a : cc.camera_b;
  const cv::Mat before = readFrame(o.before), after = readFrame(o.after);
  if (after.cols != cam.width_px || after.rows != cam.height_px)
    throw CliError(o.after + ": " + std::to_string(after.cols) + "x" + std::to_string(after.rows) +
                   ", but the scenario's camera of face " + o.face + " is " + std::to_string(cam.width_px) + "x" +
                   std::to_string(cam.height_px));
  const pipeline::MarkFinderResult r = pipeline::findMarks(before, after, cam, o.finder);
  if (!r.ok()) throw CliError(o.before + ", " + o.after + ": " + r.error);
  if (o.json) {
    Json marks = Json::array();
    for (const auto& m : r.marks)
      marks.push_back({{"x2d_mm", rounded(m.x2d_mm, 1e-3)},
                       {"u_px", rounded(m.u_px, 1e-3)},
                       {"v_px", rounded(m.v_px, 1e-3)},
                       {"area_px", m.area_px}});
    const Json j = {{"face", o.face},
                    {"before", o.before},
                    {"after", o.after},
                    {"x_origin_px", cam.x_origin_px},
                    {"mm_per_px", cam.mm_per_px},
                    {"flip_columns", cam.flip_columns},
                    {"marks", marks},
                    {"rejected_small", r.rejected_small},
                    {"rejected_large", r.rejected_large}};
    std::cout << j.dump(2) << "\n";
  } else {
    std::cout << "face " << o.face << ": " << r.marks.size() << " mark(s) (columns to x_2d: origin " << cam.x_origin_px
              << " px, " << cam.mm_per_px << " mm/px" << (cam.flip_columns ? ", flipped" : "") << ")\n";
    std::cout << std::fixed;
    for (std::size_t i = 0; i < r.marks.size(); ++i) {
      const pipeline::Mark& m = r.marks[i];
      std::cout << "  " << i + 1 << ": x2d_mm " << std::setprecision(3) << m.x2d_mm << " (column "
                << std::setprecision(1) << m.u_px << ", row " << m.v_px << ", " << m.area_px << " px)\n";
    }
    if (r.rejected_small + r.rejected_large > 0)
      std::cout << "  passed over: " << r.rejected_small << " blob(s) under " << o.finder.min_area_px << " px, "
                << r.rejected_large << " over " << o.finder.max_area_px << " px\n";
  }
  if (r.marks.empty())
    throw CliError("no mark found: nothing in " + o.after + " is " + std::to_string(o.finder.min_increase) +
                   " grey levels brighter than in " + o.before + " over " + std::to_string(o.finder.min_area_px) +
                   " px or more");
  return 0;
}

}  // namespace

Command addMarksCommand(CLI::App& app) {
  auto o = std::make_shared<MarksOptions>();
  app.add_option("--scenario", o->scenario, "Scenario YAML file: the 2D cameras' geometry (x_origin, mm per pixel)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--set", o->sets, "Override a scenario key: key.path=value (repeatable)");
  app.add_option("--face", o->face, "The face the camera looks at: A or B")->capture_default_str();
  app.add_option("--before", o->before, "The camera's frame of the resting billet before the marks")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--after", o->after, "... and after them, the billet not moved")->required()->check(CLI::ExistingFile);
  app.add_option("--min-increase", o->finder.min_increase, "Grey levels (8-bit) a mark's pixels gain")->capture_default_str();
  app.add_option("--min-area-px", o->finder.min_area_px, "Smaller blobs are passed over")->capture_default_str();
  app.add_option("--max-area-px", o->finder.max_area_px, "... and larger ones")->capture_default_str();
  app.add_flag("--json", o->json, "Print one JSON object");
  return [o] { return marksCommand(*o); };
}

}  // namespace billetmark::app
