#include "gl_backend.hpp"

#include <cstddef>
#include <cstring>

namespace billetmark::render::detail {
namespace {

using ClipControlFn = void (*)(GLenum, GLenum);

std::string shaderLog(GLuint shader) {
  GLint len = 0;
  glGetShaderiv(shader, GL_INFO_LOG_LENGTH, &len);
  std::string log(static_cast<std::size_t>(len > 1 ? len : 1), '\0');
  glGetShaderInfoLog(shader, len, nullptr, log.data());
  return log;
}

std::string programLog(GLuint program) {
  GLint len = 0;
  glGetProgramiv(program, GL_INFO_LOG_LENGTH, &len);
  std::string log(static_cast<std::size_t>(len > 1 ? len : 1), '\0');
  glGetProgramInfoLog(program, len, nullptr, log.data());
  return log;
}

GLuint makeTexture(GLenum internal_format, int w, int h) {
  GLuint t = 0;
  glGenTextures(1, &t);
  glBindTexture(GL_TEXTURE_2D, t);
  glTexStorage2D(GL_TEXTURE_2D, 1, internal_format, w, h);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
  return t;
}

}  // namespace

GlBackend::GlBackend() : dummy_(4 * 16 * 16, 0) {
  const int attribs_core[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 0, OSMESA_STENCIL_BITS, 0,
                              OSMESA_PROFILE, OSMESA_CORE_PROFILE, OSMESA_CONTEXT_MAJOR_VERSION, 4,
                              OSMESA_CONTEXT_MINOR_VERSION, 5, 0};
  ctx_ = OSMesaCreateContextAttribs(attribs_core, nullptr);
  if (ctx_ == nullptr) {
    const int attribs_compat[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 0,
                                  OSMESA_PROFILE, OSMESA_COMPAT_PROFILE,
                                  OSMESA_CONTEXT_MAJOR_VERSION, 4, OSMESA_CONTEXT_MINOR_VERSION, 5, 0};
    ctx_ = OSMesaCreateContextAttribs(attribs_compat, nullptr);
  }
  if (ctx_ == nullptr) {
    error_ = "OSMesa: no OpenGL 4.5 context (OSMesaCreateContextAttribs failed)";
    return;
  }
  if (!makeCurrent()) return;
  // Reversed depth with a [0, 1] clip range: float depth keeps ~1e-7 relative precision at all
  // distances (depth = near / z).
  auto clip_control = reinterpret_cast<ClipControlFn>(OSMesaGetProcAddress("glClipControl"));
  if (clip_control == nullptr) {
    error_ = "OpenGL: glClipControl (GL 4.5 / ARB_clip_control) unavailable";
    return;
  }
  clip_control(GL_LOWER_LEFT, GL_ZERO_TO_ONE);
  glGenVertexArrays(1, &vao_);
  glBindVertexArray(vao_);
  glGenBuffers(1, &vbo_);
  glGenBuffers(1, &ebo_);
  glBindBuffer(GL_ARRAY_BUFFER, vbo_);
  glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, ebo_);
  const GLsizei stride = sizeof(GpuVertex);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 4, GL_FLOAT, GL_FALSE, stride, reinterpret_cast<void*>(offsetof(GpuVertex, clip)));
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 4, GL_FLOAT, GL_FALSE, stride, reinterpret_cast<void*>(offsetof(GpuVertex, pclip)));
  glEnableVertexAttribArray(2);
  glVertexAttribPointer(2, 2, GL_FLOAT, GL_FALSE, stride, reinterpret_cast<void*>(offsetof(GpuVertex, surf)));
  glEnableVertexAttribArray(3);
  glVertexAttribPointer(3, 4, GL_FLOAT, GL_FALSE, stride, reinterpret_cast<void*>(offsetof(GpuVertex, local)));
  glEnableVertexAttribArray(4);
  glVertexAttribPointer(4, 4, GL_FLOAT, GL_FALSE, stride, reinterpret_cast<void*>(offsetof(GpuVertex, misc)));
  glEnableVertexAttribArray(5);
  glVertexAttribPointer(5, 4, GL_FLOAT, GL_FALSE, stride, reinterpret_cast<void*>(offsetof(GpuVertex, params)));
  glEnableVertexAttribArray(6);
  glVertexAttribIPointer(6, 4, GL_UNSIGNED_INT, stride, reinterpret_cast<void*>(offsetof(GpuVertex, ids)));
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  if (!buildPrograms()) return;
  if (glGetError() != GL_NO_ERROR) error_ = "OpenGL: error while setting up the context";
}

GlBackend::~GlBackend() {
  if (ctx_ == nullptr) return;
  if (makeCurrent()) {
    destroyTarget(mt);
    destroyTarget(d3);
    destroyTarget(shadow);
    auto del = [](GLuint p) {
      if (p != 0) glDeleteProgram(p);
    };
    for (GLuint p : mt_surface) del(p);
    for (GLuint p : mt_decal) del(p);
    for (GLuint p : d3_surface) del(p);
    for (GLuint p : d3_decal) del(p);
    del(d3_shadow);
    glDeleteBuffers(1, &vbo_);
    glDeleteBuffers(1, &ebo_);
    glDeleteVertexArrays(1, &vao_);
  }
  OSMesaDestroyContext(ctx_);
}

bool GlBackend::makeCurrent() {
  if (ctx_ == nullptr) return false;
  if (OSMesaGetCurrentContext() == ctx_) return true;
  if (!OSMesaMakeCurrent(ctx_, dummy_.data(), GL_UNSIGNED_BYTE, 16, 16)) {
    error_ = "OSMesa: OSMesaMakeCurrent failed";
    return false;
  }
  return true;
}

std::string GlBackend::description() {
  if (!makeCurrent()) return error_;
  const auto* r = reinterpret_cast<const char*>(glGetString(GL_RENDERER));
  const auto* v = reinterpret_cast<const char*>(glGetString(GL_VERSION));
  return std::string(r != nullptr ? r : "?") + " | " + (v != nullptr ? v : "?");
}

GLuint GlBackend::buildProgram(const char* name, const std::string& vs, const std::string& fs) {
  auto compile = [&](GLenum type, const std::string& src) -> GLuint {
    const GLuint s = glCreateShader(type);
    const char* text = src.c_str();
    glShaderSource(s, 1, &text, nullptr);
    glCompileShader(s);
    GLint ok = 0;
    glGetShaderiv(s, GL_COMPILE_STATUS, &ok);
    if (!ok) {
      error_ = std::string("GLSL ") + name + (type == GL_VERTEX_SHADER ? " vertex" : " fragment") +
               " shader: " + shaderLog(s);
      glDeleteShader(s);
      return 0;
    }
    return s;
  };
  const GLuint v = compile(GL_VERTEX_SHADER, vs);
  if (v == 0) return 0;
  const GLuint f = compile(GL_FRAGMENT_SHADER, fs);
  if (f == 0) {
    glDeleteShader(v);
    return 0;
  }
  const GLuint p = glCreateProgram();
  glAttachShader(p, v);
  glAttachShader(p, f);
  glLinkProgram(p);
  glDeleteShader(v);
  glDeleteShader(f);
  GLint ok = 0;
  glGetProgramiv(p, GL_LINK_STATUS, &ok);
  if (!ok) {
    error_ = std::string("GLSL ") + name + " link: " + programLog(p);
    glDeleteProgram(p);
    return 0;
  }
  return p;
}

bool GlBackend::buildPrograms() {
  const std::string vs = shaderVertex();
  for (int k = 0; k < 4; ++k) {
    mt_surface[k] = buildProgram("mt_surface", vs, shaderMtSurface(k));
    d3_surface[k] = buildProgram("depth_surface", vs, shaderDepthSurface(k));
    if (mt_surface[k] == 0 || d3_surface[k] == 0) return false;
  }
  for (int k = 1; k <= 6; ++k) {
    mt_decal[k] = buildProgram("mt_decal", vs, shaderMtDecal(k));
    if (mt_decal[k] == 0) return false;
  }
  for (int k = 0; k < 4; ++k) {
    d3_decal[k] = buildProgram("depth_decal", vs, shaderDepthDecal(k));
    if (d3_decal[k] == 0) return false;
  }
  d3_shadow = buildProgram("shadow", vs, shaderShadow());
  return d3_shadow != 0;
}

GLint GlBackend::uniform(GLuint program, const char* name) {
  for (const CachedUniform& u : uniforms_) {
    if (u.program == program && std::strcmp(u.name, name) == 0) return u.location;
  }
  const GLint loc = glGetUniformLocation(program, name);
  uniforms_.push_back({program, name, loc});
  return loc;
}

void GlBackend::destroyTarget(RenderTarget& t) {
  if (t.fbo != 0) glDeleteFramebuffers(1, &t.fbo);
  for (GLuint& c : t.color) {
    if (c != 0) glDeleteTextures(1, &c);
    c = 0;
  }
  if (t.depth != 0) glDeleteTextures(1, &t.depth);
  t = RenderTarget{};
}

bool GlBackend::ensureMtTarget(int w, int h) {
  if (mt.fbo != 0 && mt.width == w && mt.height == h) return true;
  destroyTarget(mt);
  glGenFramebuffers(1, &mt.fbo);
  glBindFramebuffer(GL_FRAMEBUFFER, mt.fbo);
  mt.color[0] = makeTexture(GL_R32F, w, h);
  glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, mt.color[0], 0);
  mt.depth = makeTexture(GL_DEPTH_COMPONENT32F, w, h);
  glFramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, mt.depth, 0);
  const GLenum bufs[] = {GL_COLOR_ATTACHMENT0};
  glDrawBuffers(1, bufs);
  mt.width = w;
  mt.height = h;
  if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE) {
    error_ = "OpenGL: MT render target incomplete";
    destroyTarget(mt);
    return false;
  }
  return true;
}

bool GlBackend::ensureDepthTarget(int w, int h) {
  if (d3.fbo != 0 && d3.width == w && d3.height == h) return true;
  destroyTarget(d3);
  glGenFramebuffers(1, &d3.fbo);
  glBindFramebuffer(GL_FRAMEBUFFER, d3.fbo);
  d3.color[0] = makeTexture(GL_R8, w, h);
  glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, d3.color[0], 0);
  d3.color[1] = makeTexture(GL_R8UI, w, h);
  glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT1, GL_TEXTURE_2D, d3.color[1], 0);
  d3.depth = makeTexture(GL_DEPTH_COMPONENT32F, w, h);
  glFramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, d3.depth, 0);
  const GLenum bufs[] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1};
  glDrawBuffers(2, bufs);
  d3.width = w;
  d3.height = h;
  if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE) {
    error_ = "OpenGL: 3D render target incomplete";
    destroyTarget(d3);
    return false;
  }
  return true;
}

bool GlBackend::ensureShadowTarget(int w, int h) {
  if (shadow.fbo != 0 && shadow.width == w && shadow.height == h) return true;
  destroyTarget(shadow);
  glGenFramebuffers(1, &shadow.fbo);
  glBindFramebuffer(GL_FRAMEBUFFER, shadow.fbo);
  shadow.depth = makeTexture(GL_DEPTH_COMPONENT32F, w, h);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_COMPARE_MODE, GL_COMPARE_REF_TO_TEXTURE);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_COMPARE_FUNC, GL_GEQUAL);
  glFramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, shadow.depth, 0);
  glDrawBuffer(GL_NONE);
  glReadBuffer(GL_NONE);
  shadow.width = w;
  shadow.height = h;
  if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE) {
    error_ = "OpenGL: shadow render target incomplete";
    destroyTarget(shadow);
    return false;
  }
  return true;
}

void GlBackend::upload(const std::vector<GpuVertex>& vertices, const std::vector<std::uint32_t>& indices) {
  glBindVertexArray(vao_);
  glBindBuffer(GL_ARRAY_BUFFER, vbo_);
  const std::size_t vbytes = vertices.size() * sizeof(GpuVertex);
  if (vbytes > vbo_capacity_) {
    vbo_capacity_ = vbytes + vbytes / 2;
    glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(vbo_capacity_), nullptr, GL_STREAM_DRAW);
  }
  if (vbytes > 0) glBufferSubData(GL_ARRAY_BUFFER, 0, static_cast<GLsizeiptr>(vbytes), vertices.data());
  glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, ebo_);
  const std::size_t ibytes = indices.size() * sizeof(std::uint32_t);
  if (ibytes > ebo_capacity_) {
    ebo_capacity_ = ibytes + ibytes / 2;
    glBufferData(GL_ELEMENT_ARRAY_BUFFER, static_cast<GLsizeiptr>(ebo_capacity_), nullptr, GL_STREAM_DRAW);
  }
  if (ibytes > 0) glBufferSubData(GL_ELEMENT_ARRAY_BUFFER, 0, static_cast<GLsizeiptr>(ibytes), indices.data());
}

void GlBackend::drawRange(std::size_t first_index, std::size_t count) {
  if (count == 0) return;
  glDrawElements(GL_TRIANGLES, static_cast<GLsizei>(count), GL_UNSIGNED_INT,
                 reinterpret_cast<void*>(first_index * sizeof(std::uint32_t)));
}

}  // namespace billetmark::render::detail
