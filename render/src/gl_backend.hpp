#pragma once
// OSMesa context, shader programs and render targets. Internal: the only place, with
// renderer.cpp, that includes GL headers.

#define GL_GLEXT_PROTOTYPES 1
#include <GL/osmesa.h>
#include <GL/gl.h>
#include <GL/glext.h>

#include <cstdint>
#include <string>
#include <vector>

namespace billetmark::render::detail {

/// One vertex as the shaders read it (all cameras; unused fields left zero).
struct GpuVertex {
  float clip[4];    ///< camera clip coordinates
  float pclip[4];   ///< projector clip coordinates (3D camera)
  float surf[2];    ///< sheet coordinates (perimeter, along) or texture coordinates, m
  float local[4];   ///< decal: (across, along its axis, pixel footprint, decal length), m
  float misc[4];    ///< MT: (electrons per unit radiance, -, -, -); 3D: (irradiance, cos camera, cos projector, -)
  float params[4];  ///< per kind (see shaders.cpp)
  std::uint32_t ids[4];  ///< (kind, texture or item seed, noise key, -)
};
static_assert(sizeof(GpuVertex) == 104, "GpuVertex layout");

struct RenderTarget {
  GLuint fbo = 0;
  GLuint color[2] = {0, 0};
  GLuint depth = 0;
  int width = 0;
  int height = 0;
};

class GlBackend {
 public:
  GlBackend();
  ~GlBackend();
  GlBackend(const GlBackend&) = delete;
  GlBackend& operator=(const GlBackend&) = delete;

  const std::string& error() const { return error_; }
  bool makeCurrent();
  std::string description();

  /// MT: R32F electrons + depth. 3D: R8 intensity + R8UI flags + depth. Shadow: depth only.
  bool ensureMtTarget(int w, int h);
  bool ensureDepthTarget(int w, int h);
  bool ensureShadowTarget(int w, int h);

  void upload(const std::vector<GpuVertex>& vertices, const std::vector<std::uint32_t>& indices);
  void drawRange(std::size_t first_index, std::size_t count);

  // Programs, one per surface or decal kind (llvmpipe executes both sides of a branch).
  GLuint mt_surface[4] = {0, 0, 0, 0};   ///< billet, roller, floor, billet without ground patches
  GLuint mt_decal[7] = {0, 0, 0, 0, 0, 0, 0};  ///< by decal kind 1..6
  GLuint d3_shadow = 0;
  GLuint d3_surface[4] = {0, 0, 0, 0};   ///< billet, roller, floor, billet without ground patches
  GLuint d3_decal[4] = {0, 0, 0, 0};  ///< chalk, crack, wet flag, wet darkening
  RenderTarget mt;
  RenderTarget d3;
  RenderTarget shadow;

  /// Uniform location (cached per program and name).
  GLint uniform(GLuint program, const char* name);

 private:
  bool buildPrograms();
  GLuint buildProgram(const char* name, const std::string& vs, const std::string& fs);
  void destroyTarget(RenderTarget& t);

  OSMesaContext ctx_ = nullptr;
  std::vector<unsigned char> dummy_;  ///< the default framebuffer OSMesa needs (unused)
  GLuint vao_ = 0;
  GLuint vbo_ = 0;
  GLuint ebo_ = 0;
  std::size_t vbo_capacity_ = 0;
  std::size_t ebo_capacity_ = 0;
  std::string error_;
  struct CachedUniform {
    GLuint program;
    const char* name;
    GLint location;
  };
  std::vector<CachedUniform> uniforms_;
};

/// GLSL sources (shaders.cpp), specialised by kind.
std::string shaderVertex();
std::string shaderShadow();
std::string shaderMtSurface(int surf);
std::string shaderMtDecal(int kind);
std::string shaderDepthSurface(int surf);
std::string shaderDepthDecal(int mode);

}  // namespace billetmark::render::detail
