// billetmark detect: 2D flaw detection (Section 4.1) on recorded MT frames of one face, with
// overlays that show what was found, what was rejected and why.
//
// Frame convention: row 0 of frame k lies k * step_mm behind row 0 of the first frame, rows grow
// toward the billet's tail, column c is x_2d = c * mm_per_px (or (width - 1 - c) * mm_per_px with
// --flip-columns).
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <fcntl.h>
#include <unistd.h>

#include "cli_error.hpp"
#include "commands.hpp"
#include "json_out.hpp"
#include "pipeline/detection.hpp"

namespace billetmark::app {
namespace {

namespace fs = std::filesystem;

struct DetectOptions {
  std::vector<std::string> images;
  std::string face = "A";
  double mm_per_px = 0.0;
  double step_mm = 0.0;
  bool flip_columns = false;
  std::vector<double> face_range_mm;
  double billet_length_mm = 0.0;
  double min_length_mm = -1.0;
  double max_gap_mm = -1.0;
  double peak_threshold_sigma = -1.0;
  double corner_radius_mm = 4.0;
  bool json = false;
  std::string overlay_dir;
};

/// The frames in order: files as given, directories expanded to their PNG/TIFF files by name.
std::vector<fs::path> listFrames(const std::vector<std::string>& inputs) {
  std::vector<fs::path> out;
  for (const std::string& in : inputs) {
    const fs::path p(in);
    std::error_code ec;
    if (fs::is_directory(p, ec)) {
      std::vector<fs::path> files;
      for (const auto& e : fs::directory_iterator(p)) {
        std::string ext = e.path().extension().string();
        std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
        if (e.is_regular_file() && (ext == ".png" || ext == ".tif" || ext == ".tiff")) {
          files.push_back(e.path());
        }
      }
      std::sort(files.begin(), files.end());
      if (files.empty()) throw CliError("no PNG or TIFF frames in directory " + in);
      out.insert(out.end(), files.begin(), files.end());
    } else if (fs::is_regular_file(p, ec)) {
      out.push_back(p);
    } else {
      throw CliError("no such image file or directory: " + in);
    }
  }
  if (out.empty()) throw CliError("no frames given (--images)");
  return out;
}

/// Silences the image codecs' own stderr chatter ("libpng error: ...") while reading: a bad
/// file gets one clear line from us instead.
class QuietStderr {
 public:
  QuietStderr() : saved_(dup(STDERR_FILENO)) {
    const int null_fd = open("/dev/null", O_WRONLY);
    if (saved_ >= 0 && null_fd >= 0) dup2(null_fd, STDERR_FILENO);
    if (null_fd >= 0) close(null_fd);
  }
  ~QuietStderr() {
    if (saved_ >= 0) {
      dup2(saved_, STDERR_FILENO);
      close(saved_);
    }
  }
  QuietStderr(const QuietStderr&) = delete;
  QuietStderr& operator=(const QuietStderr&) = delete;

 private:
  int saved_;
};

cv::Mat readFrame(const fs::path& p) {
  cv::Mat m;
  {
    QuietStderr quiet;
    m = cv::imread(p.string(), cv::IMREAD_UNCHANGED);
  }
  if (m.empty()) throw CliError("cannot read image " + p.string() + " (corrupt or not PNG/TIFF)");
  return m;
}

/// Mono8 view of a frame for drawing (Mono16 scaled by its maximum).
cv::Mat toBgr(const cv::Mat& frame) {
  cv::Mat grey;
  if (frame.depth() == CV_16U) {
    double mx = 0;
    cv::minMaxLoc(frame, nullptr, &mx);
    frame.convertTo(grey, CV_8U, mx > 0 ? 255.0 / mx : 1.0);
  } else if (frame.depth() == CV_8U) {
    grey = frame;
  } else {
    frame.convertTo(grey, CV_8U);
  }
  cv::Mat bgr;
  if (grey.channels() == 1) {
    cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
  } else {
    bgr = grey.clone();
  }
  return bgr;
}

struct FrameRecord {
  fs::path path;
  pipeline::FrameReport report;
  std::vector<pipeline::StripPeak> peaks;
};

void drawOverlays(const std::vector<FrameRecord>& frames, const std::vector<pipeline::DetectedFlaw>& flaws,
                  const std::vector<pipeline::RejectedLine>& rejected, const pipeline::FlawDetector& det,
                  double mm_per_px, const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw CliError("cannot create overlay directory " + dir.string() + ": " + ec.message());
  const cv::Scalar green(60, 220, 60), red(40, 40, 230), yellow(0, 220, 255), grey(160, 160, 160);
  for (const FrameRecord& f : frames) {
    cv::Mat img = toBgr(readFrame(f.path));
    const double row0 = f.report.row0_mm;
    const int rows = img.rows;
    auto rowOf = [&](double along) { return (along - row0) / mm_per_px; };
    auto segment = [&](double x2d, double slope, double start, double length, const cv::Scalar& c,
                       const std::string& label, int thickness) {
      const double a0 = std::max(start, row0), a1 = std::min(start + length, row0 + rows * mm_per_px);
      if (a1 <= a0) return;
      const cv::Point p0(static_cast<int>(std::lround(det.columnOf(x2d + slope * (a0 - start)))),
                         static_cast<int>(std::lround(rowOf(a0))));
      const cv::Point p1(static_cast<int>(std::lround(det.columnOf(x2d + slope * (a1 - start)))),
                         static_cast<int>(std::lround(rowOf(a1))));
      // Two parallel lines either side, so the indication itself stays visible.
      cv::line(img, p0 + cv::Point(-12, 0), p1 + cv::Point(-12, 0), c, thickness, cv::LINE_AA);
      cv::line(img, p0 + cv::Point(12, 0), p1 + cv::Point(12, 0), c, thickness, cv::LINE_AA);
      if (start >= row0 && start < row0 + rows * mm_per_px) {
        cv::circle(img, p0, 14, c, thickness, cv::LINE_AA);
      }
      cv::putText(img, label, p0 + cv::Point(18, 28), cv::FONT_HERSHEY_SIMPLEX, 0.8, c, 2, cv::LINE_AA);
    };
    for (const auto& p : f.peaks) {
      cv::circle(img, cv::Point(static_cast<int>(std::lround(p.x_px)), static_cast<int>(std::lround(p.row))), 2,
                 yellow, -1);
    }
    for (const auto& r : rejected) {
      // Long candidates get their reason written; fragments (scratch pieces, specks) are only
      // outlined, so that the labels stay readable.
      std::ostringstream s;
      if (r.length_mm >= 8.0) {
        s << "rejected: " << pipeline::toString(r.reason) << " (" << std::fixed
          << std::setprecision(1) << r.length_mm << " mm, w " << r.width_mm << ")";
      }
      segment(r.x2d_mm, r.slope, r.start_mm, std::max(r.length_mm, 1.0), red, s.str(), 1);
    }
    for (const auto& fl : flaws) {
      std::ostringstream s;
      s << "flaw " << fl.id << ": x2d " << std::fixed << std::setprecision(1) << fl.x2d_mm << " mm, L "
        << fl.length_mm << " mm";
      segment(fl.x2d_mm, fl.slope, fl.start_mm, fl.length_mm, green, s.str(), 2);
    }
    std::ostringstream head;
    head << f.path.filename().string() << "  row 0 at " << std::fixed << std::setprecision(1) << row0
         << " mm  " << pipeline::toString(f.report.status);
    cv::putText(img, head.str(), cv::Point(20, 40), cv::FONT_HERSHEY_SIMPLEX, 1.0, grey, 2, cv::LINE_AA);
    const fs::path out = dir / (f.path.stem().string() + "_overlay.png");
    if (!cv::imwrite(out.string(), img)) throw CliError("cannot write overlay " + out.string());
  }
}

int run(const DetectOptions& o) {
  if (!(o.mm_per_px > 0.0)) throw CliError("--mm-per-px must be > 0");
  if (!(o.step_mm > 0.0)) throw CliError("--step-mm must be > 0");
  if (!o.face_range_mm.empty() && o.face_range_mm.size() != 2) {
    throw CliError("--face-range-mm takes two values: MIN,MAX");
  }
  const std::vector<fs::path> paths = listFrames(o.images);
  const cv::Mat first = readFrame(paths.front());

  pipeline::DetectionCameraConfig cam;
  cam.width_px = first.cols;
  cam.height_px = first.rows;
  cam.mm_per_px = o.mm_per_px;
  cam.mm_per_px_along = o.mm_per_px;
  cam.flip_columns = o.flip_columns;
  cam.x_origin_px = o.flip_columns ? first.cols - 1 : 0.0;
  constexpr double kCountsPerMm = 1000.0;  // frame positions in micrometres
  cam.counts_per_mm = kCountsPerMm;
  cam.face_min_x2d_mm = o.face_range_mm.empty() ? 0.0 : o.face_range_mm[0];
  cam.face_max_x2d_mm = o.face_range_mm.empty() ? 0.0 : o.face_range_mm[1];  // 0,0: no edge test
  cam.billet_length_mm = o.billet_length_mm;
  pipeline::DetectionConfig cfg;
  if (o.min_length_mm >= 0) cfg.min_length_mm = o.min_length_mm;
  if (o.max_gap_mm >= 0) cfg.max_gap_mm = o.max_gap_mm;
  if (o.peak_threshold_sigma > 0) cfg.peak_threshold_sigma = o.peak_threshold_sigma;
  // The glow along a rounded corner reaches onto the face: the edge margin covers the radius, as
  // a scenario's billet.corner_radius_mm sets it for the line.
  cfg.setCornerRadius(o.corner_radius_mm);
  const pipeline::Face face = o.face == "A" ? pipeline::Face::kA : pipeline::Face::kB;
  pipeline::FlawDetector det(face, cam, cfg);
  if (!det.configError().empty()) throw CliError(det.configError());

  const bool progress = isatty(STDERR_FILENO) && !o.json;
  std::vector<FrameRecord> records;
  std::vector<pipeline::DetectedFlaw> flaws;
  int unusable = 0;
  for (size_t k = 0; k < paths.size(); ++k) {
    const cv::Mat frame = k == 0 ? first : readFrame(paths[k]);
    const auto count = static_cast<std::int64_t>(std::llround(k * o.step_mm * kCountsPerMm));
    FrameRecord rec;
    rec.path = paths[k];
    rec.report = det.push(frame, count);
    rec.peaks = det.lastPeaks();
    if (rec.report.status != pipeline::FrameStatus::kOk) {
      ++unusable;
      std::cerr << "billetmark: warning: " << paths[k].string() << ": "
                << pipeline::toString(rec.report.status) << ": " << rec.report.message << "\n";
    }
    for (auto& f : det.takeFlaws()) flaws.push_back(std::move(f));
    records.push_back(std::move(rec));
    if (progress) std::cerr << "\rdetect: frame " << (k + 1) << "/" << paths.size() << std::flush;
  }
  if (progress) std::cerr << "\n";
  det.finish();
  for (auto& f : det.takeFlaws()) flaws.push_back(std::move(f));
  std::sort(flaws.begin(), flaws.end(),
            [](const auto& a, const auto& b) { return a.start_mm < b.start_mm; });

  if (!o.overlay_dir.empty()) {
    drawOverlays(records, flaws, det.rejected(), det, o.mm_per_px, o.overlay_dir);
  }

  if (o.json) {
    Json out;
    out["flaws"] = Json::array();
    for (const auto& f : flaws) {
      Json j;
      j["face"] = pipeline::toString(f.face);
      j["x2d_mm"] = rounded(f.x2d_mm, 1e-3);
      j["start_mm"] = rounded(f.start_mm, 1e-3);
      j["length_mm"] = rounded(f.length_mm, 1e-3);
      j["width_mm"] = rounded(f.width_mm, 1e-3);
      j["score"] = rounded(f.score, 1e-3);
      j["open_at_start"] = f.open_at_start;
      j["open_at_end"] = f.open_at_end;
      j["crosses_blind_frame"] = f.crosses_blind_frame;
      j["has_descriptor"] = f.descriptor.has_value();
      out["flaws"].push_back(j);
    }
    out["rejected"] = Json::array();
    for (const auto& r : det.rejected()) {
      if (r.length_mm < 5.0) continue;  // specks and noise: counted below, not listed
      out["rejected"].push_back({{"reason", pipeline::toString(r.reason)},
                                 {"x2d_mm", rounded(r.x2d_mm, 1e-3)},
                                 {"start_mm", rounded(r.start_mm, 1e-3)},
                                 {"length_mm", rounded(r.length_mm, 1e-3)},
                                 {"width_mm", rounded(r.width_mm, 1e-3)}});
    }
    out["rejected_total"] = det.rejected().size();
    out["frames"] = Json::array();
    for (const auto& r : records) {
      Json j{{"file", r.path.filename().string()},
             {"status", pipeline::toString(r.report.status)},
             {"row0_mm", rounded(r.report.row0_mm, 1e-3)}};
      if (!r.report.message.empty()) j["message"] = r.report.message;
      out["frames"].push_back(j);
    }
    std::cout << out.dump(2) << "\n";
  } else {
    std::cout << flaws.size() << " flaw(s) on face " << o.face << " in " << paths.size()
              << " frame(s); " << det.rejected().size() << " candidate(s) rejected\n";
    std::cout << std::fixed << std::setprecision(2);
    for (const auto& f : flaws) {
      std::cout << "  flaw " << f.id << ": x2d " << f.x2d_mm << " mm, start " << f.start_mm
                << " mm, length " << f.length_mm << " mm, width " << f.width_mm << " mm, score "
                << f.score << (f.open_at_start ? ", open at start" : "")
                << (f.open_at_end ? ", runs off the end" : "")
                << (f.crosses_blind_frame ? ", crosses a blind frame" : "") << "\n";
    }
    if (!o.overlay_dir.empty()) std::cout << "overlays in " << o.overlay_dir << "\n";
  }
  // Exit 2: detection ran, but some frames could not be used (listed on stderr).
  return unusable > 0 ? 2 : 0;
}

}  // namespace

Command addDetectCommand(CLI::App& app) {
  auto o = std::make_shared<DetectOptions>();
  app.add_option("--images", o->images, "Frames in order: PNG/TIFF files or directories")
      ->required()
      ->expected(1, -1);
  app.add_option("--face", o->face, "Face the camera looks at")
      ->check(CLI::IsMember({"A", "B"}))
      ->capture_default_str();
  app.add_option("--mm-per-px", o->mm_per_px, "Pixel size on the face, mm")->required();
  app.add_option("--step-mm", o->step_mm, "Travel between consecutive frames, mm")->required();
  app.add_flag("--flip-columns", o->flip_columns,
               "x_2d grows toward lower columns (the other mounting)");
  app.add_option("--face-range-mm", o->face_range_mm,
                 "The face's extent in x_2d, MIN,MAX mm: lines within the edge margin are corner glow")
      ->delimiter(',');
  app.add_option("--corner-radius-mm", o->corner_radius_mm,
                 "The billet's corner radius, mm: with --face-range-mm, lines within it and 2.5 mm more of "
                 "the face's ends are corner glow")
      ->check(CLI::Range(0.0, 30.0))
      ->capture_default_str();
  app.add_option("--billet-length-mm", o->billet_length_mm, "Rows past the tail are ignored");
  app.add_option("--min-length-mm", o->min_length_mm, "Shorter lines are rejected (default 40)");
  app.add_option("--max-gap-mm", o->max_gap_mm, "Gaps between dashes bridged up to (default 15)");
  app.add_option("--threshold-sigma", o->peak_threshold_sigma,
                 "Peak threshold in strip-noise sigmas (default 4.5)");
  app.add_flag("--json", o->json, "Print the flaws as JSON");
  app.add_option("--overlay", o->overlay_dir, "Write PNG overlays of every frame here");
  return [o] { return run(*o); };
}

}  // namespace billetmark::app
