#pragma once
// Off-screen rendering of the twin's sensors (OSMesa, llvmpipe; no display). A Renderer owns one
// OpenGL context and its buffers and reuses them from frame to frame; it is not thread-safe (one
// per thread). The free functions use one Renderer per calling thread.
//
// Only what a camera can see is drawn: billets are culled in 50 mm chunks against the view
// frustum and tessellated (SurfaceAppearance::texture_mesh_step_m) over the visible part only, the
// faces turned away from an MT camera left out; rollers are culled whole;
// clutter, wet patches and decals are generated per surface cell, for visible cells only.
//
// Cost (llvmpipe on 2 cores): shading is the budget. Each value-noise octave costs about 1 ns a
// pixel, a triangle about 0.6 us of (serial) setup, so meshes are coarse (20 mm) with per-vertex
// shading and distortion, and every surface and decal kind has its own shader (llvmpipe runs both
// sides of a branch). BILLETMARK_RENDER_PROFILE=1 prints per-stage wall and CPU times on stderr.
//
// Determinism: the same scene, configuration and frame seed give bit-identical images, depth and
// truth (on one build and machine: the shaders run on llvmpipe, whose results do not depend on
// its thread count). All randomness is counter-based (a hash of seed, stream and pixel or cell).

#include <cstdint>
#include <memory>
#include <string>

#include "render/depth_camera.hpp"
#include "render/mt_camera.hpp"
#include "render/scene_state.hpp"

namespace billetmark::render {

/// Problems that make `camera` useless on `scene` (beyond camera.validate() and
/// scene.validate()): "T_world_camera: ..." when the camera sees no part of any billet.
std::string validateView(const SceneState& scene, const MtCameraConfig& camera);
std::string validateView(const SceneState& scene, const DepthCameraConfig& camera);

class Renderer {
 public:
  Renderer();
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  /// Empty when the OpenGL context works; otherwise why not (every render then fails with it).
  const std::string& status() const;
  /// GL_RENDERER and GL_VERSION of the context.
  std::string glDescription() const;

  /// One MT frame. On invalid input (scene, camera, view): `error` set naming the field, no image.
  MtImage render(const SceneState& scene, const MtCameraConfig& camera, std::uint64_t frame_seed);
  /// The same into `out`, reusing its buffers.
  void render(const SceneState& scene, const MtCameraConfig& camera, std::uint64_t frame_seed,
              MtImage& out);

  /// One 3D frame. On invalid input: `error` set naming the field, no data.
  DepthCapture render(const SceneState& scene, const DepthCameraConfig& camera,
                      std::uint64_t frame_seed);
  void render(const SceneState& scene, const DepthCameraConfig& camera, std::uint64_t frame_seed,
              DepthCapture& out);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// This thread's Renderer: one OpenGL context and one set of compiled programs for everything
/// that renders on this thread (the twins of successive trials share it, so a sweep compiles its
/// shaders once per worker, not once per trial).
Renderer& threadRenderer();

/// One frame with this thread's Renderer.
MtImage render(const SceneState& scene, const MtCameraConfig& camera, std::uint64_t frame_seed);
DepthCapture render(const SceneState& scene, const DepthCameraConfig& camera,
                    std::uint64_t frame_seed);

}  // namespace billetmark::render
