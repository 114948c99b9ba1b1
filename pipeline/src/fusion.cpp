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
                  const std::optional<Eigen::Vector3d>& p_sif, const FusionConfig& config) {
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
  r.separation_m = (*p_proj - *p_sif).norm();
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
