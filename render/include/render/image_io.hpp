#pragma once
// PNG files of the sensors' output, through OpenCV (kept out of this header). Each returns "" on
// success, else the problem.

#include <string>

#include "render/depth_camera.hpp"
#include "render/mt_camera.hpp"

namespace billetmark::render {

/// The MT image as it came off the sensor: 8-bit PNG for Mono8, 16-bit PNG for Mono16 (values
/// as delivered, LSB-aligned).
std::string writeMtPng(const std::string& path, const MtImage& image);
/// Mono16 scaled to 16 bits (value << (16 - bit_depth)) so a viewer shows it full range.
std::string writeMtPngForViewing(const std::string& path, const MtImage& image);

/// Z16 depth as a 16-bit PNG (units of depth_scale_m; 0 = no return).
std::string writeZ16Png(const std::string& path, const DepthCapture& capture);
/// The aligned Mono8 intensity image.
std::string writeIntensityPng(const std::string& path, const DepthCapture& capture);
/// A picture of the depth for people: [near_m, far_m] mapped to a colour ramp, no return black.
std::string writeDepthPreviewPng(const std::string& path, const DepthCapture& capture,
                                 double near_m, double far_m);

}  // namespace billetmark::render
