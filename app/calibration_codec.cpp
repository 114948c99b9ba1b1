// A calibration as bytes (calibration_codec.hpp).
#include "calibration_codec.hpp"

#include <cstdint>
#include <stdexcept>

#include "process_pool.hpp"

namespace billetmark::app {
namespace {

void put(ByteWriter& w, const Eigen::Vector3d& v) {
  w.put(v.x());
  w.put(v.y());
  w.put(v.z());
}
void get(ByteReader& r, Eigen::Vector3d& v) {
  double x = 0, y = 0, z = 0;
  r.get(x);
  r.get(y);
  r.get(z);
  v = Eigen::Vector3d(x, y, z);
}

}  // namespace

std::string encodeCalibration(const CalibrationOutcome& c) {
  ByteWriter w;
  w.put(c.error);
  for (int i = 0; i < 9; ++i) w.put(c.cam3d_to_manip.R.data()[i]);
  put(w, c.cam3d_to_manip.t);
  w.put(c.rms_mm);
  w.put(c.points);
  w.put(c.placements);
  w.put(c.flagged);
  put(w, c.static_a.origin_m);
  put(w, c.static_a.direction);
  put(w, c.static_b.origin_m);
  put(w, c.static_b.direction);
  w.put(c.static_calibrated);
  w.put(c.static_rms_a_mm);
  w.put(c.static_rms_b_mm);
  w.put(static_cast<std::uint64_t>(c.pairs.size()));
  for (const pipeline::PointPair& p : c.pairs) {
    w.put(p.id);
    put(w, p.p_manip_m);
    put(w, p.q_cam_m);
  }
  w.put(static_cast<std::uint64_t>(c.mt_pairs.size()));
  for (const pipeline::StaticPair& p : c.mt_pairs) {
    w.put(p.id);
    w.put(p.face);
    w.put(p.x2d_m);
    put(w, p.p_manip_m);
  }
  w.put(c.angle_to_truth_deg);
  w.put(c.translation_to_truth_mm);
  return w.take();
}

CalibrationOutcome decodeCalibration(const std::string& bytes) {
  ByteReader r(bytes);
  CalibrationOutcome c;
  r.get(c.error);
  double m[9];
  for (double& x : m) r.get(x);
  c.cam3d_to_manip.R = Eigen::Map<const Eigen::Matrix3d>(m);
  get(r, c.cam3d_to_manip.t);
  r.get(c.rms_mm);
  r.get(c.points);
  r.get(c.placements);
  r.get(c.flagged);
  get(r, c.static_a.origin_m);
  get(r, c.static_a.direction);
  get(r, c.static_b.origin_m);
  get(r, c.static_b.direction);
  r.get(c.static_calibrated);
  r.get(c.static_rms_a_mm);
  r.get(c.static_rms_b_mm);
  std::uint64_t n = 0;
  r.get(n);
  if (n > bytes.size()) throw std::runtime_error("calibration: pair count longer than the message");
  c.pairs.resize(n);
  for (pipeline::PointPair& p : c.pairs) {
    r.get(p.id);
    get(r, p.p_manip_m);
    get(r, p.q_cam_m);
  }
  r.get(n);
  if (n > bytes.size()) throw std::runtime_error("calibration: pair count longer than the message");
  c.mt_pairs.resize(n);
  for (pipeline::StaticPair& p : c.mt_pairs) {
    r.get(p.id);
    r.get(p.face);
    r.get(p.x2d_m);
    get(r, p.p_manip_m);
  }
  r.get(c.angle_to_truth_deg);
  r.get(c.translation_to_truth_mm);
  if (!r.atEnd()) throw std::runtime_error("calibration: bytes left over in the message");
  return c;
}

}  // namespace billetmark::app
