#pragma once
// Fusion of the two relocalization candidates (Eq. 6): the descriptor's point P_sif when it lies
// within h2 of the projection's point P_proj, else P_proj (optionally measured across the billet
// only: FusionConfig::along_from_descriptor).

#include <Eigen/Core>
#include <optional>
#include <string>

namespace billetmark::pipeline {

struct FusionConfig {
  /// Eq. 6 threshold on |P_proj - P_sif|, m. The paper gives no value. The projection is good
  /// to about 0.2 mm across in the twin and a descriptor match to about 0.5 mm, so a match
  /// further than 1 mm from P_proj is more likely a wrong match than a better point
  /// (docs/figures.md, 'Where the deviation comes from'). With along_from_descriptor that holds
  /// across the billet; along it the descriptor's window bounds the match.
  double h2_m = 0.001;
  /// Beyond the paper (off: Eq. 6 as written, on the 3D distance). P_proj's position along the
  /// billet is not a measurement: it lies where the encoders put the start. On, the
  /// distance Eq. 6 compares with h2 leaves out the component along the billet's axis, and a
  /// P_sif so taken brings its own position along the billet: the encoders' error in carrying the
  /// start to the 3D camera is measured there and marked out, as far as the descriptor's search
  /// window along the billet reaches (descriptor.search_half_along_mm).
  bool along_from_descriptor = false;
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
  /// |P_proj - P_sif| when both exist; with along_from_descriptor, without the component along
  /// the billet's axis.
  double separation_m = 0.0;
  /// (P_sif - P_proj) along the billet's axis when both exist and the axis was given, m: where
  /// the descriptor found the start, from where the encoders put it (+ toward the tail).
  double sif_along_m = 0.0;
  std::string message;
};

/// along_axis: the billet's axis in the camera frame, unit, pointing toward its tail. Needed
/// with config.along_from_descriptor when there is a P_sif (refused without it); otherwise only
/// sif_along_m uses it.
FusionResult fuse(const std::optional<Eigen::Vector3d>& p_proj,
                  const std::optional<Eigen::Vector3d>& p_sif, const FusionConfig& config = {},
                  const std::optional<Eigen::Vector3d>& along_axis = std::nullopt);

}  // namespace billetmark::pipeline
