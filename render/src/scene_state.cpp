#include "render/scene_state.hpp"

#include <cmath>

#include "validate_util.hpp"

namespace billetmark::render {
namespace {

std::string geometryProblems(const sim::BilletGeometry& g) {
  detail::Problems p;
  p.positive(g.width_m, "width_m");
  p.positive(g.length_m, "length_m");
  p.require(std::isfinite(g.corner_radius_m) && g.corner_radius_m >= 0.0 &&
                g.corner_radius_m < 0.5 * g.width_m,
            "corner_radius_m must be in [0, width_m / 2)");
  p.positive(g.density_kg_m3, "density_kg_m3");
  p.finite(g.bow_m, "bow_m");
  p.finite(g.twist_rad_per_m, "twist_rad_per_m");
  return p.str();
}

std::string flawProblems(const sim::FlawLine& f, const sim::BilletGeometry& g) {
  detail::Problems p;
  p.require(f.face == sim::BilletFace::kA || f.face == sim::BilletFace::kB, "face must be A or B");
  p.require(std::isfinite(f.across_m) && f.across_m >= 0.0 && f.across_m <= g.width_m,
            "across_m must be in [0, billet width]");
  p.nonNegative(f.start_m, "start_m");
  p.positive(f.length_m, "length_m");
  p.positive(f.width_m, "width_m");
  p.nonNegative(f.contrast, "contrast");
  p.nonNegative(f.dash_period_m, "dash_period_m");
  p.fraction(f.dash_duty, "dash_duty");
  return p.str();
}

std::string chalkProblems(const sim::ChalkStroke& c) {
  detail::Problems p;
  p.positive(c.width_m, "width_m");
  p.require(!c.points.empty(), "points must not be empty");
  for (std::size_t i = 0; i < c.points.size(); ++i) {
    p.require(c.points[i].allFinite(), "points[" + std::to_string(i) + "] must be finite");
  }
  return p.str();
}

}  // namespace

std::string MtSurface::validate() const {
  detail::Problems p;
  p.fraction(flaw_brightness_variation, "flaw_brightness_variation");
  p.fraction(flaw_width_variation, "flaw_width_variation");
  p.nonNegative(corner_glow_radiance, "corner_glow_radiance");
  p.positive(corner_glow_width_m, "corner_glow_width_m");
  p.fraction(corner_glow_variation, "corner_glow_variation");
  p.require(std::isfinite(scratch_density_per_m2) && scratch_density_per_m2 >= 0.0 &&
                scratch_density_per_m2 <= 1e5,
            "scratch_density_per_m2 must be in [0, 1e5]");
  p.positive(scratch_length_min_m, "scratch_length_min_m");
  p.range(scratch_length_min_m, scratch_length_max_m, "scratch_length_min_m",
          "scratch_length_max_m");
  p.require(scratch_length_max_m <= 0.2, "scratch_length_max_m must be <= 0.2");
  p.positive(scratch_width_m, "scratch_width_m");
  p.require(std::isfinite(scratch_radiance_min) && scratch_radiance_min >= 0.0,
            "scratch_radiance_min must be finite and >= 0");
  p.range(scratch_radiance_min, scratch_radiance_max, "scratch_radiance_min",
          "scratch_radiance_max");
  p.require(std::isfinite(clump_density_per_m2) && clump_density_per_m2 >= 0.0 &&
                clump_density_per_m2 <= 1e5,
            "clump_density_per_m2 must be in [0, 1e5]");
  p.positive(clump_diameter_min_m, "clump_diameter_min_m");
  p.range(clump_diameter_min_m, clump_diameter_max_m, "clump_diameter_min_m",
          "clump_diameter_max_m");
  p.require(clump_diameter_max_m <= 0.05, "clump_diameter_max_m must be <= 0.05");
  p.require(std::isfinite(clump_radiance_min) && clump_radiance_min >= 0.0,
            "clump_radiance_min must be finite and >= 0");
  p.range(clump_radiance_min, clump_radiance_max, "clump_radiance_min", "clump_radiance_max");
  p.require(std::isfinite(speck_density_per_m2) && speck_density_per_m2 >= 0.0 &&
                speck_density_per_m2 <= 1e6,
            "speck_density_per_m2 must be in [0, 1e6]");
  p.positive(speck_diameter_min_m, "speck_diameter_min_m");
  p.range(speck_diameter_min_m, speck_diameter_max_m, "speck_diameter_min_m",
          "speck_diameter_max_m");
  p.require(speck_diameter_max_m <= 0.01, "speck_diameter_max_m must be <= 0.01");
  p.nonNegative(speck_radiance, "speck_radiance");
  return p.str();
}

std::string WetPatches::validate() const {
  detail::Problems p;
  p.require(std::isfinite(density_per_m2) && density_per_m2 >= 0.0 && density_per_m2 <= 1e4,
            "density_per_m2 must be in [0, 1e4]");
  p.positive(radius_min_m, "radius_min_m");
  p.range(radius_min_m, radius_max_m, "radius_min_m", "radius_max_m");
  p.require(radius_max_m <= 0.05, "radius_max_m must be <= 0.05");
  return p.str();
}

std::string RollerGeometry::validate() const {
  detail::Problems p;
  p.finite(centre_x_m, "centre_x_m");
  p.finite(y_m, "y_m");
  p.finite(z_m, "z_m");
  p.positive(groove_radius_m, "groove_radius_m");
  p.positive(groove_depth_m, "groove_depth_m");
  p.require(std::isfinite(half_width_m) && half_width_m > groove_depth_m,
            "half_width_m must be finite and > groove_depth_m");
  return p.str();
}

std::string SurfaceAppearance::validate() const {
  detail::Problems p;
  p.fraction(mill_scale_contrast, "mill_scale_contrast");
  p.require(std::isfinite(mill_scale_size_m) && mill_scale_size_m >= 1e-4,
            "mill_scale_size_m must be finite and >= 1e-4");
  p.fraction(grinding_coverage, "grinding_coverage");
  p.fraction(grinding_contrast, "grinding_contrast");
  p.require(std::isfinite(grinding_pitch_m) && grinding_pitch_m >= 1e-5,
            "grinding_pitch_m must be finite and >= 1e-5");
  p.fraction(grain_contrast, "grain_contrast");
  p.require(std::isfinite(grain_size_m) && grain_size_m >= 1e-5,
            "grain_size_m must be finite and >= 1e-5");
  p.require(std::isfinite(texture_mesh_step_m) && texture_mesh_step_m >= 1e-3 &&
                texture_mesh_step_m <= 0.025,
            "texture_mesh_step_m must be in [0.001, 0.025] (the ground field's 80 mm cells)");
  p.fraction(steel_albedo, "steel_albedo");
  p.fraction(chalk_albedo, "chalk_albedo");
  p.fraction(roller_albedo, "roller_albedo");
  p.fraction(floor_albedo, "floor_albedo");
  p.fraction(crack_darkening, "crack_darkening");
  p.positive(crack_width_m, "crack_width_m");
  p.fraction(wet_darkening, "wet_darkening");
  p.nonNegative(steel_uv_radiance, "steel_uv_radiance");
  p.require(std::isfinite(uv_texture_gain) && uv_texture_gain >= 0.0 && uv_texture_gain <= 10.0,
            "uv_texture_gain must be in [0, 10]");
  p.nonNegative(chalk_uv_radiance, "chalk_uv_radiance");
  p.nonNegative(roller_uv_radiance, "roller_uv_radiance");
  p.nonNegative(floor_uv_radiance, "floor_uv_radiance");
  return p.str();
}

std::string SceneState::validate() const {
  detail::Problems p;
  for (std::size_t i = 0; i < billets.size(); ++i) {
    const BilletInstance& b = billets[i];
    const std::string name = "billets[" + std::to_string(i) + "].";
    p.appendPrefixed(name + "geometry.", geometryProblems(b.geometry));
    p.pose(b.T_world_billet, name + "T_world_billet");
    const std::string geometry_problems = geometryProblems(b.geometry);
    for (std::size_t j = 0; j < b.flaws.size(); ++j) {
      if (!geometry_problems.empty()) break;
      p.appendPrefixed(name + "flaws[" + std::to_string(j) + "].",
                       flawProblems(b.flaws[j], b.geometry));
    }
    for (std::size_t j = 0; j < b.chalk.size(); ++j) {
      p.appendPrefixed(name + "chalk[" + std::to_string(j) + "].", chalkProblems(b.chalk[j]));
    }
    p.appendPrefixed(name + "mt.", b.mt.validate());
    p.appendPrefixed(name + "wet.", b.wet.validate());
  }
  for (std::size_t i = 0; i < rollers.size(); ++i) {
    p.appendPrefixed("rollers[" + std::to_string(i) + "].", rollers[i].validate());
  }
  p.finite(floor.z_m, "floor.z_m");
  p.positive(floor.half_extent_m, "floor.half_extent_m");
  p.appendPrefixed("appearance.", appearance.validate());
  return p.str();
}

double LineLayout::ridgeZ() const { return pass_line_z_m + billet_width_m * std::sqrt(2.0); }

std::string LineLayout::validate() const {
  detail::Problems p;
  p.positive(billet_width_m, "billet_width_m");
  p.finite(pass_line_z_m, "pass_line_z_m");
  p.require(std::isfinite(floor_z_m) && floor_z_m < pass_line_z_m - roller_contact_radius_m,
            "floor_z_m must be finite and below the rollers' axes");
  p.range(first_roller_y_m, last_roller_y_m, "first_roller_y_m", "last_roller_y_m");
  p.positive(roller_pitch_m, "roller_pitch_m");
  p.positive(roller_contact_radius_m, "roller_contact_radius_m");
  p.require(std::isfinite(groove_depth_m) && groove_depth_m > billet_width_m / std::sqrt(2.0),
            "groove_depth_m must exceed the billet's half diagonal (the side corners sit in the V)");
  p.require(std::isfinite(roller_half_width_m) && roller_half_width_m > groove_depth_m,
            "roller_half_width_m must exceed groove_depth_m");
  p.finite(mt_station_y_m, "mt_station_y_m");
  p.positive(mt_standoff_m, "mt_standoff_m");
  p.finite(depth_station_y_m, "depth_station_y_m");
  p.positive(depth_height_m, "depth_height_m");
  return p.str();
}

Eigen::Isometry3d nominalBilletPose(const LineLayout& line, double head_y_m) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = Eigen::Vector3d(0.0, head_y_m, line.ridgeZ());
  return T;
}

std::vector<RollerGeometry> rollerTable(const LineLayout& line) {
  std::vector<RollerGeometry> out;
  if (!line.validate().empty()) return out;
  for (double y = line.first_roller_y_m; y <= line.last_roller_y_m + 1e-9; y += line.roller_pitch_m) {
    RollerGeometry r;
    r.y_m = y;
    r.groove_radius_m = line.roller_contact_radius_m;
    r.z_m = line.pass_line_z_m - line.roller_contact_radius_m;
    r.groove_depth_m = line.groove_depth_m;
    r.half_width_m = line.roller_half_width_m;
    out.push_back(r);
  }
  return out;
}

SceneState emptyLineScene(const LineLayout& line) {
  SceneState s;
  s.rollers = rollerTable(line);
  s.floor.z_m = line.floor_z_m;
  return s;
}

}  // namespace billetmark::render
