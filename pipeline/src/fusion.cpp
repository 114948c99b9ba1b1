#include "pipeline/fusion.hpp"

#include <cmath>

namespace billetmark::pipeline {

std::string FusionConfig::validate() const {
  if (!(h2_m > 0.0) || !std::isfinite(h2_m)) return "fusion.h2_mm must be > 0";
  return {};
}

const char* toString(FusionBranch b) {
  switch (b) {
    case FusionBranch::kDescriptor: return "descriptor";
    case FusionBranch::kProjectionDisagree: return "projection_disagree";
    case FusionBranch::kProjectionNoMatch: return "projection_no_match";
    case FusionBranch::kNone: return "none";
  }
  return "?";
}

FusionResult fuse(const std::optional<Eigen::Vector3d>& p_proj,
                  const std::optional<Eigen::Vector3d>& p_sif, const FusionConfig& config,
                  const std::optional<Eigen::Vector3d>& along_axis) {
  FusionResult r;
  r.p_proj = p_proj;
  r.p_sif = p_sif;
  const std::string err = config.validate();
  if (!err.empty()) {
    r.message = err;
    return r;
  }
  if (!p_proj || !p_proj->allFinite()) {
    r.message = "no projection point (face extraction or Eq. 5 failed)";
    r.p_proj.reset();
    return r;
  }
  r.ok = true;
  if (!p_sif || !p_sif->allFinite()) {
    r.branch = FusionBranch::kProjectionNoMatch;
    r.point_cam_m = *p_proj;
    r.p_sif.reset();
    return r;
  }
  const bool axis_ok = along_axis && along_axis->allFinite() && std::abs(along_axis->norm() - 1.0) < 1e-6;
  if (config.along_from_descriptor && !axis_ok) {
    r.ok = false;
    r.message = "fusion.along_from_descriptor needs the billet's axis (a finite unit vector)";
    return r;
  }
  Eigen::Vector3d d = *p_sif - *p_proj;
  if (axis_ok) {
    r.sif_along_m = d.dot(*along_axis);
    if (config.along_from_descriptor) d -= r.sif_along_m * *along_axis;
  }
  r.separation_m = d.norm();
  if (r.separation_m <= config.h2_m) {
    r.branch = FusionBranch::kDescriptor;
    r.point_cam_m = *p_sif;
  } else {
    r.branch = FusionBranch::kProjectionDisagree;
    r.point_cam_m = *p_proj;
  }
  return r;
}

}  // namespace billetmark::pipeline
