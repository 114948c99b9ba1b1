#pragma once
// What the twin's sensors see: billets (geometry, pose, flaws, chalk, the particle clutter left
// by magnetic-particle testing, wet patches left by the cleaning), V-rollers and the floor, and
// how all of it looks to the two kinds of camera. Eigen only; SI inside (m, rad, s).
//
// Frames (shared/DESIGN.md, "Units and frames"; billet frame B and the across-face coordinate:
// sim/scene.hpp):
// - World W: +Y along travel, +Z up, +X = Y x Z. The default line (LineLayout) puts the grooves'
//   apex at Z = 0 (so the nominal ridge at Z = L sqrt 2) and the 2D detection station at Y = 0.
// - Rollers are V-rollers revolved about an axis parallel to X_W: a 90 degree groove whose walls
//   carry the billet's two lower faces, flanges either side.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <vector>

#include "sim/scene.hpp"

namespace billetmark::render {

/// What magnetic-particle testing left on a billet's faces A and B besides the flaws'
/// indications: the false indications a detector must reject. Positions are drawn from `seed` in
/// billet coordinates (cells of the surface, each with its own counter-based stream), so every
/// frame and every camera sees the same clutter at the same place on the billet, and switching
/// one kind off leaves the others where they were. Radiances are relative to the nominal
/// fluorescence of a flaw (FlawLine::contrast = 1 under nominal UV irradiance).
struct MtSurface {
  std::uint64_t seed = 1;  ///< fixes where the false indications are on this billet

  // Flaw indications (the FlawLine list gives position, width, contrast, dashes).
  double flaw_brightness_variation = 0.2;  ///< relative swing of a flaw's brightness along it, 0..1
  double flaw_width_variation = 0.15;      ///< relative swing of a flaw's width along it, 0..1

  bool corner_glow_enabled = true;       ///< particles held by the flux leaking at the corners
  double corner_glow_radiance = 0.6;     ///< peak radiance on the corner line
  double corner_glow_width_m = 0.003;    ///< Gaussian sigma of the glow across the corner, m
  double corner_glow_variation = 0.5;    ///< relative swing of the glow along the corner, 0..1

  bool scratches_enabled = true;          ///< short scratches holding particles, random angles
  double scratch_density_per_m2 = 60.0;   ///< mean count per m^2 of face
  double scratch_length_min_m = 0.003;    ///< m
  double scratch_length_max_m = 0.025;    ///< m
  double scratch_width_m = 0.00025;       ///< m
  double scratch_radiance_min = 0.15;     ///< radiance is uniform in [min, max]
  double scratch_radiance_max = 0.45;

  bool clumps_enabled = true;          ///< clumps of particles (blobs)
  double clump_density_per_m2 = 120.0; ///< mean count per m^2 of face
  double clump_diameter_min_m = 0.0008;
  double clump_diameter_max_m = 0.004;
  double clump_radiance_min = 0.25;
  double clump_radiance_max = 0.8;

  bool specks_enabled = true;           ///< tiny saturated specks
  double speck_density_per_m2 = 500.0;  ///< mean count per m^2 of face
  double speck_diameter_min_m = 0.00015;
  double speck_diameter_max_m = 0.0005;
  double speck_radiance = 6.0;          ///< far above a flaw: saturates the sensor

  /// Empty when valid; otherwise every problem, each naming its field, "; "-separated.
  std::string validate() const;
};

/// Wet patches the magnetic-particle cleaning leaves behind (seen by the 3D camera, which then
/// loses returns or gets noisier there; DepthCameraConfig says how much). Discs of random radius
/// on faces A and B, drawn per surface cell from `seed` like MtSurface.
struct WetPatches {
  std::uint64_t seed = 2;        ///< fixes where the patches are on this billet
  double density_per_m2 = 6.0;   ///< mean count per m^2 of face
  double radius_min_m = 0.004;   ///< m
  double radius_max_m = 0.018;   ///< m
  std::string validate() const;
};

/// One billet on the table.
struct BilletInstance {
  sim::BilletGeometry geometry;                                  ///< shape and texture seed
  Eigen::Isometry3d T_world_billet = Eigen::Isometry3d::Identity();  ///< pose of B in W
  std::vector<sim::FlawLine> flaws;                              ///< flaws on faces A and B
  std::vector<sim::ChalkStroke> chalk;                           ///< chalk left on it, B frame
  MtSurface mt;                                                  ///< MT false indications
  WetPatches wet;                                                ///< cleaning leftovers
};

/// A V-roller: a body of revolution about an axis parallel to X_W through (centre_x_m, y_m, z_m).
/// Profile (radius against the axial coordinate x from the roller's middle): the 90 degree groove
/// r = groove_radius_m + |x| up to the flange radius groove_radius_m + groove_depth_m, then flat
/// out to |x| = half_width_m. The groove bottom's top line is where the billet's bottom corner
/// sits: axis height = bottom corner Z - groove_radius_m.
struct RollerGeometry {
  double centre_x_m = 0.0;        ///< middle of the roller along X_W, m
  double y_m = 0.0;               ///< axis position along travel, m
  double z_m = -0.15;             ///< axis height, m
  double groove_radius_m = 0.15;  ///< radius at the groove bottom, m
  double groove_depth_m = 0.120;  ///< flange radius minus groove radius, m (>= the billet's half diagonal)
  double half_width_m = 0.25;     ///< half the barrel length along X_W, m
  std::string validate() const;
};

/// The floor under the table: the plane Z = z_m.
struct FloorPlane {
  bool enabled = true;   ///< whether the floor is drawn
  double z_m = -0.75;    ///< height, m
  double half_extent_m = 40.0;  ///< drawn as a square this far either side of the origin, m
};

/// How surfaces look, to both cameras. The surface texture is one procedural function of the
/// position on the billet (perimeter and along coordinates, see billet_surface.hpp) seeded by
/// BilletGeometry::texture_seed: mill-scale patches, ground patches with grinding streaks, fine
/// grain. It multiplies the steel's fluorescence background under UV and its albedo under the 3D
/// camera's light, so the same spot has the same structure in both images. The texture value is
/// 1 +/- the contrasts below (mean about 1).
struct SurfaceAppearance {
  double mill_scale_contrast = 0.25;  ///< swing between scale patches and bare steel, 0..1
  double mill_scale_size_m = 0.008;   ///< typical size of a scale patch, m
  double grinding_coverage = 0.15;    ///< share of the surface that was spot-ground, 0..1
  double grinding_contrast = 0.2;     ///< swing of the grinding streaks inside ground areas, 0..1
  double grinding_pitch_m = 0.0015;   ///< typical spacing of the streaks, m
  double grain_contrast = 0.12;       ///< swing of the fine grain, 0..1
  double grain_size_m = 0.0007;       ///< grain size, m (a coarser pixel records it with less contrast)
  /// Billets are tessellated this finely (along and across) in every camera: the ground-patch
  /// field (80 mm cells) is evaluated at the vertices and interpolated, m.
  double texture_mesh_step_m = 0.02;

  // Under the 3D camera's own light (Lambert).
  double steel_albedo = 0.35;       ///< diffuse reflectance of the steel, 0..1
  double chalk_albedo = 0.9;        ///< of chalk
  double roller_albedo = 0.22;      ///< of the rollers
  double floor_albedo = 0.12;       ///< of the floor
  double crack_darkening = 0.3;     ///< albedo lost on a flaw's crack centre (particles washed off), 0..1
  double crack_width_m = 0.0003;    ///< width of the crack a flaw leaves (indication width aside), m
  double wet_darkening = 0.35;      ///< albedo lost in a wet patch, 0..1

  // Under UV (radiance relative to a flaw of contrast 1).
  double steel_uv_radiance = 0.08;   ///< dark steel background
  double uv_texture_gain = 2.5;      ///< the texture's swing under UV relative to its swing in albedo
                                     ///< (scale and bare steel hold background particles differently)
  double chalk_uv_radiance = 0.22;   ///< chalk, faintly fluorescent
  double roller_uv_radiance = 0.015; ///< rollers
  double floor_uv_radiance = 0.01;   ///< floor

  std::string validate() const;
};

/// Everything the sensors can see at one instant.
struct SceneState {
  std::vector<BilletInstance> billets;
  std::vector<RollerGeometry> rollers;
  FloorPlane floor;
  SurfaceAppearance appearance;
  /// Empty when valid; otherwise every problem, naming the field (e.g. "billets[0].flaws[2].width_m").
  std::string validate() const;
};

/// The default line of shared/DESIGN.md, as far as the sensors need it. Heights and roller
/// positions follow sim::LineConfig (twin_config.hpp): Z = pass_line_z_m is the grooves' apex,
/// where the nominal billet's (sharp) bottom corner lies, so its ridge is L sqrt 2 higher.
struct LineLayout {
  double billet_width_m = 0.140;   ///< side L of the square billet, m
  double pass_line_z_m = 0.0;      ///< Z of the grooves' apex (V bottom line), m
  double floor_z_m = -0.75;        ///< height of the floor, m
  double first_roller_y_m = -15.0; ///< first roller axis, m
  double last_roller_y_m = 27.0;   ///< no roller beyond this, m
  double roller_pitch_m = 2.0;     ///< spacing of the V-rollers, m
  double roller_contact_radius_m = 0.15;  ///< roller radius at the groove's apex, m
  double groove_depth_m = 0.120;   ///< apex to flange top, m
  double roller_half_width_m = 0.25;     ///< m
  double mt_station_y_m = 0.0;     ///< the 2D cameras look at Y = this, m
  double mt_standoff_m = 0.40;     ///< 2D camera centre to its face's centre line, m
  double depth_station_y_m = 10.0; ///< the 3D camera looks down at Y = this, m
  double depth_height_m = 0.55;    ///< 3D camera centre above the nominal ridge, m
  /// Z of the nominal ridge: pass_line_z_m + billet_width_m * sqrt 2.
  double ridgeZ() const;
  std::string validate() const;
};

/// The nominal billet pose: ridge on X = 0 at Z = line.ridgeZ(), head at Y = head_y_m, axes of B
/// parallel to W.
Eigen::Isometry3d nominalBilletPose(const LineLayout& line, double head_y_m);

/// V-rollers every pitch from first_roller_y_m to last_roller_y_m, grooves under the nominal
/// billet.
std::vector<RollerGeometry> rollerTable(const LineLayout& line);

/// A scene with the rollers and floor of `line` and no billet.
SceneState emptyLineScene(const LineLayout& line);

}  // namespace billetmark::render
