// billetmark devices: the commissioning check of a site file. Every device the site drives from
// the plant (not `sim`) is made by its backend, opened, started and asked once for what the
// line will ask of it: a frame from each 2D camera (software trigger; saved as PNG with --out),
// one acquisition of the 3D camera,
// a count from each encoder, every photo-eye, the manipulator's state and its chalk holder's
// travel sensor where it has one (it is never moved). One
// line per device says what came back or why nothing did; the exit code is 0 when every device
// answered, 5 when one did not.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "cli_error.hpp"
#include "commands.hpp"
#include "hal/plant_backends.hpp"
#include "hal/sim_line.hpp"
#include "json_out.hpp"
#include "scenarios/site_file.hpp"

namespace billetmark::app {

namespace {

namespace fs = std::filesystem;

struct DevicesOptions {
  std::string site;
  std::string out_dir;
  double timeout_s = 2.0;
  bool fake_camera = false;
};

struct Probe {
  bool ok = false;
  std::string detail;
};

std::string why(hal::Device& d, hal::Status s, const std::string& message = "") {
  std::string m = message.empty() ? d.lastError() : message;
  return std::string(hal::toString(s)) + (m.empty() ? "" : ": " + m);
}

/// Opens and starts `dev`, lets `ask` fill in the probe, then stops and closes it; an open or a
/// start that fails is the probe's answer.
template <class Dev, class Ask>
Probe probe(Dev& dev, Ask&& ask) {
  Probe p;
  if (const hal::Status s = dev.open(); s != hal::Status::kOk) {
    p.detail = "open: " + why(dev, s);
    return p;
  }
  if (const hal::Status s = dev.start(); s == hal::Status::kOk) {
    ask(p);
    dev.stop();
  } else {
    p.detail = "start: " + why(dev, s);
  }
  dev.close();
  return p;
}

Probe probeCamera(hal::Camera2D& cam, const std::string& role, const DevicesOptions& o) {
  return probe(cam, [&](Probe& p) {
    hal::Trigger2D soft;
    soft.mode = hal::Trigger2D::Mode::kSoftware;
    hal::Status s = cam.setTrigger(soft);
    if (s == hal::Status::kOk) s = cam.softwareTrigger();
    if (s != hal::Status::kOk) {
      p.detail = "software trigger: " + why(cam, s);
      return;
    }
    const auto f = cam.grab(o.timeout_s);
    if (!f.ok()) {
      p.detail = "grab: " + why(cam, f.status, f.message);
      return;
    }
    std::ostringstream d;
    const cv::Mat& im = f.value->image;
    d << im.cols << " x " << im.rows << (im.depth() == CV_8U ? " Mono8" : " Mono16") << ", frame "
      << f.value->frame_id << ", encoder count "
      << (f.value->encoder_count ? std::to_string(*f.value->encoder_count) : std::string("none (not latched)"));
    if (!o.out_dir.empty()) {
      const fs::path png = fs::path(o.out_dir) / (role + ".png");
      if (cv::imwrite(png.string(), im)) d << ", " << png.string();
      else d << ", could not write " << png.string();
    }
    p.ok = true;
    p.detail = d.str();
  });
}

/// One acquisition: the range's size, how much of it has a return and over what depths; with
/// --out the range as 16-bit PNG (its depth units) and the intensity, when the camera sends one.
Probe probeCamera3d(hal::Camera3D& cam, const DevicesOptions& o) {
  return probe(cam, [&](Probe& p) {
    if (const hal::Status s = cam.trigger(); s != hal::Status::kOk) {
      p.detail = "trigger: " + why(cam, s);
      return;
    }
    const auto f = cam.fetch(o.timeout_s);
    if (!f.ok()) {
      p.detail = "fetch: " + why(cam, f.status, f.message);
      return;
    }
    const hal::Frame3D& fr = *f.value;
    std::size_t valid = 0;
    std::uint16_t lo = 0xffff, hi = 0;
    for (std::uint16_t d : fr.depth) {
      if (d == 0) continue;
      ++valid;
      lo = std::min(lo, d);
      hi = std::max(hi, d);
    }
    std::ostringstream d;
    d << fr.width << " x " << fr.height << " range, " << std::fixed << std::setprecision(1)
      << 100.0 * static_cast<double>(valid) / static_cast<double>(std::max<std::size_t>(fr.depth.size(), 1))
      << "% with a return";
    if (valid > 0)
      d << " at " << std::setprecision(3) << lo * fr.depth_scale_m << "-" << hi * fr.depth_scale_m << " m";
    d << ", intensity " << (fr.intensity.empty() ? "none" : "Mono8");
    if (!o.out_dir.empty()) {
      const fs::path png = fs::path(o.out_dir) / "camera3d_depth.png";
      const cv::Mat depth(fr.height, fr.width, CV_16UC1, const_cast<std::uint16_t*>(fr.depth.data()));
      if (cv::imwrite(png.string(), depth)) d << ", " << png.string();
      else d << ", could not write " << png.string();
      if (!fr.intensity.empty()) {
        const fs::path ipng = fs::path(o.out_dir) / "camera3d_intensity.png";
        if (cv::imwrite(ipng.string(), fr.intensity)) d << ", " << ipng.string();
        else d << ", could not write " << ipng.string();
      }
    }
    p.ok = true;
    p.detail = d.str();
  });
}

Probe probeEncoder(hal::Encoder& e) {
  return probe(e, [&](Probe& p) {
    const auto r = e.read();
    p.ok = r.ok();
    p.detail = r.ok() ? "count " + std::to_string(r.value->count) + " (" + std::to_string(e.countsPerMm()) + " counts/mm)"
                      : "read: " + why(e, r.status, r.message);
    if (!r.ok()) return;
    // Its latch of the station's photo-eye: not having one is no fault, failing to read it is.
    const auto l = e.latch();
    if (l.ok()) {
      p.detail += ", latch: " + (l.value->sequence == 0 ? std::string("no edge yet")
                                                        : std::string("last edge ") + (l.value->rising ? "rising" : "falling") +
                                                              " at count " + std::to_string(l.value->count));
    } else if (l.status == hal::Status::kUnsupported) {
      p.detail += ", latch: none (edges at the count read)";
    } else {
      p.ok = false;
      p.detail += ", latch: " + why(e, l.status, l.message);
    }
  });
}

/// Its state only: a check never moves the arm.
Probe probeManipulator(hal::Manipulator& m) {
  return probe(m, [&](Probe& p) {
    const auto r = m.state();
    if (!r.ok()) {
      p.detail = "state: " + why(m, r.status, r.message);
      return;
    }
    p.ok = *r.value != hal::ManipulatorState::kFault;
    p.detail = std::string("state ") + hal::toString(*r.value) + (r.message.empty() ? "" : " (" + r.message + ")") +
               " (not moved)";
    // The chalk holder's travel sensor is optional; one that is fitted must answer.
    const auto c = m.chalk();
    std::ostringstream d;
    if (c.status == hal::Status::kUnsupported) {
      d << ", chalk holder: no sensor (strokes are not checked)";
    } else if (!c.ok()) {
      d << ", chalk holder: " << why(m, c.status, c.message);
      p.ok = false;
    } else {
      d << ", chalk holder " << std::fixed << std::setprecision(2) << c.value->compression_m * 1e3 << " mm in"
        << (c.value->bottomed_out ? " (bottomed out)" : "");
    }
    p.detail += d.str();
  });
}

Probe probeIo(hal::IoBus& io) {
  return probe(io, [&](Probe& p) {
    p.ok = true;
    for (const char* station : {"detection", "camera3d", "chalk"}) {
      const auto r = io.photoEye(station);
      p.detail += (p.detail.empty() ? "" : ", ") + std::string("eye ") + station + " ";
      p.detail += r.ok() ? (*r.value ? "blocked" : "clear") : why(io, r.status, r.message);
      p.ok = p.ok && r.ok();
    }
  });
}

int runDevices(const DevicesOptions& o) {
  if (!(o.timeout_s > 0.0) || o.timeout_s > 600.0) throw CliError("--timeout-s must be in (0, 600]");
  const hal::SiteConfig site = scenarios::loadSiteFile(o.site);
  if (o.fake_camera) hal::enableAravisFakeCamera();
  if (!o.out_dir.empty()) {
    std::error_code ec;
    fs::create_directories(o.out_dir, ec);
    if (ec) throw CliError("cannot create " + o.out_dir + ": " + ec.message());
  }
  // The twin serves the devices the site leaves as sim; they are not probed. They run on the
  // twin's clock only, so a plant site (clock: steady) that still has one is checked on the
  // twin's clock: the check reads no timestamps.
  hal::SiteConfig probe_site = site;
  std::string sim_devices;
  for (hal::Role role : hal::kAllRoles)
    if (site.choice(role).backend == "sim") sim_devices += (sim_devices.empty() ? "" : ", ") + std::string(hal::toString(role));
  if (!sim_devices.empty() && site.clock != "sim") probe_site.clock = "sim";
  hal::SimLine twin(hal::SimLineConfig{}, 1);
  hal::AssembledDevices d;
  const std::string err = hal::builtinRegistry().assemble(probe_site, &twin, d);
  if (!err.empty()) throw CliError(err);
  Json rows = Json::array();
  int failed = 0, probed = 0;
  std::cout << "site " << site.name << " (" << site.origin << "), clock " << site.clock;
  if (probe_site.clock != site.clock) std::cout << " (checked on the twin's clock, which its devices need: " << sim_devices << ")";
  std::cout << "\n";
  for (hal::Role role : hal::kAllRoles) {
    const std::string name = hal::toString(role);
    const hal::DeviceChoice& c = site.choice(role);
    Probe p;
    bool probe = c.backend != "sim";
    if (probe) {
      switch (role) {
        case hal::Role::kCameraA: p = probeCamera(*d.camera_a, name, o); break;
        case hal::Role::kCameraB: p = probeCamera(*d.camera_b, name, o); break;
        case hal::Role::kCamera3D: p = probeCamera3d(*d.camera3d, o); break;
        case hal::Role::kE1: p = probeEncoder(*d.e1); break;
        case hal::Role::kE2: p = probeEncoder(*d.e2); break;
        case hal::Role::kIo: p = probeIo(*d.io); break;
        case hal::Role::kManipulator: p = probeManipulator(*d.manipulator); break;
        default: probe = false; break;  // no plant backend of this build drives it
      }
    }
    const std::string state = !probe ? "not probed" : p.ok ? "ok" : "FAILED";
    if (probe) {
      ++probed;
      failed += p.ok ? 0 : 1;
    }
    std::cout << "  " << std::left << std::setw(12) << name << std::setw(8) << c.backend << state
              << (p.detail.empty() ? (probe ? "" : " (the twin's)") : "  " + p.detail) << "\n";
    rows.push_back({{"device", name}, {"backend", c.backend}, {"probed", probe}, {"ok", probe && p.ok}, {"detail", p.detail}});
  }
  if (!o.out_dir.empty()) {
    const fs::path out = fs::path(o.out_dir) / "devices.json";
    std::ofstream f(out);
    f << Json{{"site", site.name}, {"file", site.origin}, {"devices", rows}}.dump(2) << "\n";
    if (!f) throw CliError("cannot write " + out.string());
  }
  std::cout << probed << " plant device(s) probed, " << failed << " failed\n";
  return failed == 0 ? 0 : 5;
}

}  // namespace

Command addDevicesCommand(CLI::App& app) {
  auto o = std::make_shared<DevicesOptions>();
  app.add_option("--site", o->site, "Site file naming each device's backend")->required()->check(CLI::ExistingFile);
  app.add_option("--out", o->out_dir, "Write devices.json and each camera's frame (PNG) here");
  app.add_option("--timeout-s", o->timeout_s, "How long to wait for each answer, s")->capture_default_str();
  app.add_flag("--fake-camera", o->fake_camera,
               "Make Aravis' fake GigE camera (id Fake_1) findable, to try the check without a camera");
  return [o] { return runDevices(*o); };
}

}  // namespace billetmark::app
