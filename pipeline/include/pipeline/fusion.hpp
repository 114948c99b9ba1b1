#pragma once
// Fusion of the two relocalization candidates (Eq. 6): the descriptor's point P_sif when it lies
// within h2 of the projection's point P_proj, else P_proj.

#include <Eigen/Core>
#include <optional>
#include <string>

namespace billetmark::pipeline {

struct FusionConfig {
  /// Eq. 6 threshold on |P_proj - P_sif|, m. The paper gives no value. The projection is good
  /// to about 0.2 mm across in the twin and a descriptor match to about 0.5 mm, so a match
  /// further than 1 mm from P_proj is more likely a wrong match than a better point
  /// (README, 'Where the deviation comes from').
  double h2_m = 0.001;
  std::string validate() const;
};

/// Which branch of Eq. 6 gave the point.
enum class FusionBranch {
  kDescriptor,           ///< |P_proj - P_sif| <= h2: P_sif
  kProjectionDisagree,   ///< |P_proj - P_sif| > h2: P_proj
  kProjectionNoMatch,    ///< the descriptor found no match (Eq. 3 above h1): P_proj
  kNone,                 ///< no projection point: nothing to mark from
};
const char* toString(FusionBranch b);

struct FusionResult {
  bool ok = false;
  FusionBranch branch = FusionBranch::kNone;
  Eigen::Vector3d point_cam_m = Eigen::Vector3d::Zero();  ///< P_flaw-3d
  std::optional<Eigen::Vector3d> p_proj;
  std::optional<Eigen::Vector3d> p_sif;
  double separation_m = 0.0;  ///< |P_proj - P_sif| when both exist
  std::string message;
};

FusionResult fuse(const std::optional<Eigen::Vector3d>& p_proj,
                  const std::optional<Eigen::Vector3d>& p_sif, const FusionConfig& config = {});

}  // namespace billetmark::pipeline
