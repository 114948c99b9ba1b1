// GLSL of the sensors. Vertices come fully transformed from the CPU (clip coordinates computed
// in double precision with the camera's own projection, lens distortion included, and per-vertex
// shading), so the shaders only texture, profile, light-test and add noise.
#include <string>

#include "gl_backend.hpp"

namespace billetmark::render::detail {
namespace {

const char* kVertex = R"GLSL(#version 450 core
layout(location = 0) in vec4 a_clip;
layout(location = 1) in vec4 a_pclip;
layout(location = 2) in vec2 a_surf;
layout(location = 3) in vec4 a_local;
layout(location = 4) in vec4 a_misc;
layout(location = 5) in vec4 a_params;
layout(location = 6) in uvec4 a_ids;
uniform int u_from_projector;
out vec4 v_pclip;
out vec2 v_surf;
out vec4 v_local;
out vec4 v_misc;
flat out vec4 v_params;
flat out uvec4 v_ids;
void main() {
  gl_Position = u_from_projector != 0 ? a_pclip : a_clip;
  v_pclip = a_pclip;
  v_surf = a_surf;
  v_local = a_local;
  v_misc = a_misc;
  v_params = a_params;
  v_ids = a_ids;
}
)GLSL";

// Hashes, value noise, the per-pixel Gaussian and the billet's surface texture: one
// implementation for both cameras.
const char* kCommon = R"GLSL(#version 450 core
in vec4 v_pclip;
in vec2 v_surf;
in vec4 v_local;
in vec4 v_misc;
flat in vec4 v_params;
flat in uvec4 v_ids;

uint hash32(uint x) {
  x ^= x >> 16; x *= 0x7feb352du; x ^= x >> 15; x *= 0x846ca68bu; x ^= x >> 16;
  return x;
}
float u01(uint h) { return float(h >> 8) * (1.0 / 16777216.0); }
// Lattice values for value noise: the top 24 bits of one multiply per corner (enough for a
// texture; the per-pixel noise below uses the full hash). An xor-shift by 15 before taking them
// changed only bits below the top 15 (values by under 2^-15) and cost 3.5% of the 2D frame.
float lattice(uint x) {
  x *= 0x9e3779b1u;
  return float(int(x >> 8)) * (1.0 / 16777216.0);
}
float vnoise(vec2 q, uint seed) {
  vec2 i = floor(q);
  vec2 f = q - i;
  f = f * f * (3.0 - 2.0 * f);
  uint bx = uint(int(i.x)) * 0x8da6b343u;
  uint ky = uint(int(i.y)) * 0xd8163841u;
  uint bx1 = bx + 0x8da6b343u;
  uint by = ky ^ seed;
  uint by1 = (ky + 0xd8163841u) ^ seed;
  float a = lattice(bx ^ by);
  float b = lattice(bx1 ^ by);
  float c = lattice(bx ^ by1);
  float d = lattice(bx1 ^ by1);
  return mix(mix(a, b, f.x), mix(c, d, f.x), f.y);
}
float vnoise1(float t, uint seed) {
  float i = floor(t);
  float f = t - i;
  f = f * f * (3.0 - 2.0 * f);
  uint b = uint(int(i)) * 0x8da6b343u;
  return mix(lattice(b ^ seed), lattice((b + 0x8da6b343u) ^ seed), f);
}
// Near-Gaussian (sum of four uniform bytes, unit variance, tails cut at 3.46 sigma) of this
// pixel in the stream `key`.
float gaussAt(uint key) {
  uint h = hash32((uint(gl_FragCoord.x) + (uint(gl_FragCoord.y) << 14)) ^ key);
  float s = float((h & 255u) + ((h >> 8) & 255u) + ((h >> 16) & 255u) + (h >> 24));
  return (s - 510.0) * 0.0067658;
}

// The surface texture (the ground-patch field, texture_field.cpp, arrives per vertex in
// v_local.y). u_tex0 = (1 / mill-scale size, mill-scale contrast, ground threshold, grinding
// contrast), u_tex1 = (1 / grinding pitch, grain amplitude, 1 / grain size, -).
// No branches (llvmpipe runs both sides anyway).
uniform vec4 u_tex0;
uniform vec4 u_tex1;
float surfaceTexture(vec2 s, uint seed, vec2 gdir, float ground_field) {
  // Mill scale: two octaves on rotated lattices (no axis-aligned blocks), soft patch edges.
  vec2 q = s * u_tex0.x;
  vec2 q1 = mat2(0.8, -0.6, 0.6, 0.8) * q;
  vec2 q2 = mat2(0.6, 0.8, -0.8, 0.6) * q * 2.37 + vec2(17.3, 5.1);
  float n = 0.65 * vnoise(q1, seed) + 0.35 * vnoise(q2, seed ^ 0x68e31da4u);
  float scale = smoothstep(0.25, 0.75, n);
  float t = 1.0 + u_tex0.y * (0.5 - scale);
#ifndef NO_GROUND
  // Spot-ground patches: bare metal with grinding streaks. NO_GROUND: triangles whose vertices
  // all lie below the ground threshold's soft edge, where ground = 0 and mix() returns t.
  float ground = smoothstep(u_tex0.z - 0.03, u_tex0.z + 0.03, ground_field);
  float w = dot(s, gdir) * u_tex1.x;
  float st = vnoise1(w, seed ^ 0x1b56c4e9u);
  float bare = 1.0 + 0.3 * u_tex0.y + u_tex0.w * (st - 0.5) * 2.0;
  t = mix(t, bare, ground);
#endif
  t += u_tex1.y * (vnoise(s * u_tex1.z, seed ^ 0x2545f491u) - 0.5) * 2.0;
  return max(t, 0.0);
}
// Rollers: machined rings along the axial coordinate.
float rollerTexture(vec2 s) { return 0.75 + 0.5 * vnoise1(s.x * 450.0, 0x51ed270bu); }

// Line profiles of a given full width at half maximum, widened by the pixel footprint fp with
// their integral kept (thin lines get dimmer, not lost).
float superGaussProfile(float u, float fwhm, float fp) {
  float a = fwhm * 0.548;  // exp(-(x/a)^4) has FWHM 1.8248 a
  float ae = sqrt(a * a + 0.3 * fp * fp);
  float x = u / ae;
  x *= x;
  return (a / ae) * exp(-x * x);
}
float gaussProfile(float u, float fwhm, float fp) {
  float s = fwhm * 0.42466;
  float se = sqrt(s * s + 0.25 * fp * fp);
  float x = u / se;
  return (s / se) * exp(-0.5 * x * x);
}
float endFade(float v, float len, float fp) {
  return clamp(v / fp + 0.5, 0.0, 1.0) * clamp((len - v) / fp + 0.5, 0.0, 1.0);
}
// Chalk band of width w (local u across, v along the segment [0, len]), round caps where asked.
float chalkCover(float u, float v, float len, float w, float start_cap, float end_cap, float fp) {
  float before = start_cap > 0.5 ? length(vec2(u, v)) : 1e3;
  float after = end_cap > 0.5 ? length(vec2(u, v - len)) : 1e3;
  float d = v < 0.0 ? before : (v > len ? after : abs(u));
  float edge = max(0.0004, fp);
  return 1.0 - smoothstep(0.5 * w - edge, 0.5 * w + 0.5 * fp, d);
}
)GLSL";

const char* kMtSurface = R"GLSL(
// Noise-free irradiance in electrons: shot and read noise are added to the whole signal by the
// sensor model (mt_sensor.cpp).
uniform float u_radiance;  // of this kind of surface
uniform float u_uv_texture_gain;
layout(location = 0) out float o_e;
void main() {
#if SURF == 0
  float t = surfaceTexture(v_surf, v_ids.y, v_params.xy, v_local.y);
  float R = u_radiance * max(1.0 + u_uv_texture_gain * (t - 1.0), 0.05);
#elif SURF == 1
  float R = u_radiance * rollerTexture(v_surf);
#else
  float R = u_radiance * v_local.x;  // floor blotches, per vertex
#endif
  o_e = R * v_misc.x;
}
)GLSL";

// One program per decal kind (DECAL = 1 flaw, 2 scratch, 3 clump, 4 speck, 5 corner glow, 6 chalk):
// llvmpipe runs both sides of a branch under a mask, so kinds must not share a program.
const char* kMtDecal = R"GLSL(
uniform vec4 u_var;  // flaw brightness variation, flaw width variation, corner glow variation, -
layout(location = 0) out float o_e;
void main() {
  uint seed = v_ids.y;
  float u = v_local.x;
  float v = v_local.y;
  float fp = max(v_local.z, 1e-6);
  float len = v_local.w;
#if DECAL == 1  // flaw indication: (radiance, width, dash period, dash duty)
  float w = v_params.y * (1.0 + u_var.y * (2.0 * (0.6 * vnoise1(v * 70.0, seed) + 0.4 * vnoise1(v * 350.0, seed ^ 0x5bd1e995u)) - 1.0));
  float m = 1.0 + u_var.x * (2.0 * (0.7 * vnoise1(v * 90.0, seed ^ 0x9e3779b9u) +
                                    0.3 * vnoise1(v * 600.0, seed ^ 0x85ebca6bu)) - 1.0);
  float ph = v - floor(v / max(v_params.z, 1e-6)) * v_params.z;
  float on = v_params.w * v_params.z;
  float dash = v_params.z > 0.0 ? clamp(ph / fp + 0.5, 0.0, 1.0) * clamp((on - ph) / fp + 0.5, 0.0, 1.0) : 1.0;
  // Particle grain along the line; the faint halo the leakage field holds either side.
  // Peak = contrast: 88 % line, 12 % halo (a Gaussian four times as wide).
  float grain = 1.0 + u_var.x * (2.0 * vnoise(v_local.xy * 5000.0, seed ^ 0x4f6cdd1du) - 1.0);
  float halo = gaussProfile(u, 4.0 * v_params.y, fp);
  float R = v_params.x * (0.88 * superGaussProfile(u, w, fp) * m * grain + 0.12 * halo) * dash * endFade(v, len, fp);
#elif DECAL == 2  // scratch: (radiance, width)
  float taper = smoothstep(0.0, 0.2 * len, v) * smoothstep(len, 0.8 * len, v);
  float R = v_params.x * gaussProfile(u, v_params.y, fp) * taper * (0.75 + 0.5 * vnoise1(v * 700.0, seed));
#elif DECAL == 3  // particle clump: (radiance, diameter)
  vec2 q = v_local.xy / (0.5 * v_params.y);
  float re = length(q) * (0.75 + 0.5 * vnoise(q * 1.6, seed));
  float mask = 1.0 - smoothstep(0.55, 1.0, re);
  float R = v_params.x * mask * (0.55 + 0.45 * vnoise(q * 4.5, seed ^ 0x27d4eb2fu));
#elif DECAL == 4  // speck: (radiance, diameter)
  float s = v_params.y * 0.42466;
  float se2 = s * s + 0.25 * fp * fp;
  float R = v_params.x * (s * s / se2) * exp(-0.5 * dot(v_local.xy, v_local.xy) / se2);
#elif DECAL == 5  // corner glow: (radiance, sigma); u across the corner, v along
  float m = 1.0 + u_var.z * (2.0 * (0.7 * vnoise1(v * 60.0, seed) +
                                    0.3 * vnoise1(v * 400.0, seed ^ 0x632be5abu)) - 1.0);
  float x = u / v_params.y;
  float R = v_params.x * exp(-0.5 * x * x) * max(m, 0.0);
#else  // chalk: (radiance, width, start cap, end cap)
  float c = chalkCover(u, v, len, v_params.y, v_params.z, v_params.w, fp);
  float R = v_params.x * c * (0.7 + 0.6 * vnoise(v_surf * 1800.0, seed));
#endif
  float e = R * v_misc.x;
  if (!(e > 0.0)) discard;
  o_e = e;
}
)GLSL";

const char* kShadow = R"GLSL(#version 450 core
void main() {}
)GLSL";

const char* kDepthCommon = R"GLSL(
uniform sampler2DShadow u_shadow;
uniform float u_pnear;
uniform float u_bias;
uniform float u_ambient;
uniform float u_gain;      // DN per unit of irradiance * albedo
uniform float u_noise_dn;
uniform uint u_noise_key;
layout(location = 0) out vec4 o_i;
layout(location = 1) out uint o_flags;
float projectorLit() {
  vec2 ndc = v_pclip.xy / v_pclip.w;
  bool inside = v_pclip.w > 0.0 && abs(ndc.x) <= 1.0 && abs(ndc.y) <= 1.0;
  float ref = u_pnear / max(v_pclip.w - u_bias, 1e-4);
  float lit = texture(u_shadow, vec3(ndc * 0.5 + 0.5, ref));
  return inside ? lit : 0.0;
}
)GLSL";

// SURF = 0 billet (its end faces: ids.x == 3), 1 roller, 2 floor.
const char* kDepthSurface = R"GLSL(
uniform float u_albedo;  // of this kind of surface
uniform float u_cos_grazing;
uint regionLabel(float p, float L, float r) {
  float q = p < 0.0 ? p + 4.0 * L : p;
  float k = floor(q / L);
  float s = q - k * L;
  uint face = k < 0.5 ? 2u : (k < 1.5 ? 1u : 3u);
  return (s < r || s > L - r) ? 7u : face;
}
void main() {
  float lit = projectorLit();
#if SURF == 0
  uint label = v_ids.x == 3u ? 4u : regionLabel(v_surf.x, v_params.z, v_params.w);
  float alb = u_albedo * surfaceTexture(v_surf, v_ids.y, v_params.xy, v_local.y);
#elif SURF == 1
  uint label = 5u;
  float alb = u_albedo * rollerTexture(v_surf);
#else
  uint label = 6u;
  float alb = u_albedo * v_local.x;  // floor blotches, per vertex
#endif
  float I = (u_ambient + v_misc.x * lit) * alb * u_gain + u_noise_dn * gaussAt(u_noise_key);
  o_i = vec4(clamp(I * (1.0 / 255.0), 0.0, 1.0), 0.0, 0.0, 1.0);
  uint flags = label;
  flags |= min(v_misc.y, v_misc.z) < u_cos_grazing ? 8u : 0u;
  flags |= lit < 0.5 ? 16u : 0u;
  o_flags = flags;
}
)GLSL";

// MODE = 0 chalk, 1 crack, 2 wet flag, 3 wet darkening.
const char* kDepthDecal = R"GLSL(
void main() {
  float u = v_local.x;
  float v = v_local.y;
  float fp = max(v_local.z, 1e-6);
  float len = v_local.w;
  o_flags = 0u;
#if MODE == 0  // chalk: (albedo, width, start cap, end cap)
  float c = chalkCover(u, v, len, v_params.y, v_params.z, v_params.w, fp);
  if (!(c > 0.0)) discard;
  float lit = projectorLit();
  float alb = v_params.x * (0.8 + 0.4 * vnoise(v_surf * 1800.0, v_ids.y));
  float I = (u_ambient + v_misc.x * lit) * alb * u_gain + u_noise_dn * gaussAt(v_ids.z);
  o_i = vec4(clamp(I * (1.0 / 255.0), 0.0, 1.0), 0.0, 0.0, c);
#elif MODE == 1  // crack: (darkening, width)
  float d = v_params.x * gaussProfile(u, v_params.y, fp) * endFade(v, len, fp);
  if (!(d > 0.0)) discard;
  o_i = vec4(1.0 - d);
#else  // wet patch: (darkening, radius)
  vec2 q = v_local.xy / v_params.y;
  float re = length(q) * (0.8 + 0.4 * vnoise(q * 1.3, v_ids.y));
  if (re >= 1.0) discard;
#if MODE == 2
  o_i = vec4(0.0);
  o_flags = 32u;
#else
  o_i = vec4(1.0 - v_params.x * (1.0 - smoothstep(0.8, 1.0, re)));
#endif
#endif
}
)GLSL";

}  // namespace

namespace {
/// `source` (starting with its #version line) with `define` inserted after that line.
std::string withDefine(const std::string& source, const std::string& define) {
  const std::size_t eol = source.find('\n');
  return source.substr(0, eol + 1) + define + "\n" + source.substr(eol + 1);
}
}  // namespace

std::string shaderVertex() { return kVertex; }
std::string shaderShadow() { return kShadow; }
namespace {
/// SURF for surface kind `surf` (3: the billet without ground patches, SURF 0 and NO_GROUND).
std::string surfDefine(int surf) {
  return surf == 3 ? std::string("#define SURF 0\n#define NO_GROUND 1") : "#define SURF " + std::to_string(surf);
}
}  // namespace

std::string shaderMtSurface(int surf) { return withDefine(std::string(kCommon) + kMtSurface, surfDefine(surf)); }
std::string shaderMtDecal(int kind) {
  return withDefine(std::string(kCommon) + kMtDecal, "#define DECAL " + std::to_string(kind));
}
std::string shaderDepthSurface(int surf) {
  return withDefine(std::string(kCommon) + kDepthCommon + kDepthSurface, surfDefine(surf));
}
std::string shaderDepthDecal(int mode) {
  return withDefine(std::string(kCommon) + kDepthCommon + kDepthDecal, "#define MODE " + std::to_string(mode));
}

}  // namespace billetmark::render::detail
