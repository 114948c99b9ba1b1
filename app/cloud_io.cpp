// The only translation unit of the app that includes PCL (its PCD and PLY readers).
#include "cloud_io.hpp"

#include <pcl/console/print.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "cli_error.hpp"
#include "scenarios/intrinsics_file.hpp"

namespace billetmark::app {

namespace fs = std::filesystem;

namespace {

std::string extensionOf(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

/// Refuses clouds whose depths are not millimetres (e.g. metres: a 550 mm stand-off reads 0.55).
void checkMillimetres(const std::string& path, const std::vector<Eigen::Vector3f>& pts_mm,
                      const CloudReadOptions& o) {
  std::vector<float> z;
  const std::size_t step = std::max<std::size_t>(1, pts_mm.size() / 20000);
  for (std::size_t i = 0; i < pts_mm.size(); i += step)
    if (pipeline::isValidPoint(pts_mm[i])) z.push_back(std::abs(pts_mm[i].z()));
  if (z.empty()) {
    for (const auto& p : pts_mm)
      if (pipeline::isValidPoint(p)) z.push_back(std::abs(p.z()));
  }
  if (z.empty()) throw CliError(path + ": the cloud has no valid (finite) point");
  std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2), z.end());
  const double median = z[z.size() / 2];
  std::ostringstream os;
  if (median < o.min_plausible_depth_mm) {
    os << path << ": median depth is " << median << " in file units; Billetmark reads clouds in "
       << "millimetres (this looks like metres: scale it by 1000)";
    throw CliError(os.str());
  }
  if (median > o.max_plausible_depth_mm) {
    os << path << ": median depth is " << median << " in file units, beyond "
       << o.max_plausible_depth_mm << " mm: the cloud is not in millimetres";
    throw CliError(os.str());
  }
}

pipeline::PointCloud fromPcl(const pcl::PointCloud<pcl::PointXYZ>& in) {
  pipeline::PointCloud out;
  out.width = static_cast<int>(in.width);
  out.height = static_cast<int>(in.height);
  out.points.resize(in.size());
  for (std::size_t i = 0; i < in.size(); ++i) out.points[i] = in[i].getVector3fMap();
  if (static_cast<std::size_t>(out.width) * out.height != out.points.size()) {
    out.width = static_cast<int>(out.points.size());
    out.height = 1;
  }
  return out;
}

pipeline::PointCloud readPng(const std::string& path, const CloudReadOptions& o) {
  const cv::Mat img = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (img.empty()) throw CliError(path + ": cannot read the image (missing or corrupt PNG)");
  if (img.type() != CV_16UC1)
    throw CliError(path + ": a depth PNG must be 16-bit single-channel (Z16)");
  const std::string ipath =
      o.intrinsics_path.empty() ? fs::path(path).replace_extension(".yaml").string()
                                : o.intrinsics_path;
  if (!fs::exists(ipath))
    throw CliError(path + ": a depth PNG needs its intrinsics file (" + ipath +
                   " not found; pass --intrinsics)");
  const scenarios::DepthIntrinsicsFile k = scenarios::loadDepthIntrinsicsFile(ipath);
  if ((k.width && k.width != img.cols) || (k.height && k.height != img.rows))
    throw CliError(ipath + ": intrinsics are for " + std::to_string(k.width) + " x " +
                   std::to_string(k.height) + " but the image is " + std::to_string(img.cols) +
                   " x " + std::to_string(img.rows));
  std::vector<std::uint16_t> depth(img.begin<std::uint16_t>(), img.end<std::uint16_t>());
  pipeline::PointCloud cloud =
      pipeline::cloudFromZ16(depth, img.cols, img.rows, k.depth_scale_m, k.intrinsics);
  std::vector<Eigen::Vector3f> mm;
  mm.reserve(cloud.size() / 16 + 1);
  for (std::size_t i = 0; i < cloud.size(); i += 16) mm.push_back(cloud.points[i] * 1e3f);
  checkMillimetres(path, mm, o);
  return cloud;
}

}  // namespace

pipeline::PointCloud readCloud(const std::string& path, const CloudReadOptions& options) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw CliError(path + ": no such file");
  const std::string ext = extensionOf(path);
  if (ext == ".png") return readPng(path, options);
  if (ext != ".pcd" && ext != ".ply")
    throw CliError(path + ": unknown cloud format '" + ext + "' (use .pcd, .ply or a 16-bit .png)");

  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);  // errors are reported below, once
  pcl::PointCloud<pcl::PointXYZ> raw;
  int rc = -1;
  try {
    rc = ext == ".pcd" ? pcl::io::loadPCDFile(path, raw) : pcl::io::loadPLYFile(path, raw);
  } catch (const std::exception& e) {
    throw CliError(path + ": corrupt " + ext.substr(1) + " file (" + e.what() + ")");
  }
  if (rc < 0) throw CliError(path + ": not a readable " + ext.substr(1) + " file (corrupt or truncated)");
  if (raw.empty()) throw CliError(path + ": the cloud is empty");
  std::vector<Eigen::Vector3f> mm(raw.size());
  for (std::size_t i = 0; i < raw.size(); ++i) mm[i] = raw[i].getVector3fMap();
  checkMillimetres(path, mm, options);
  pipeline::PointCloud cloud = fromPcl(raw);
  for (auto& p : cloud.points) p *= 1e-3f;  // millimetres in files, metres inside
  return cloud;
}

void writeCloud(const std::string& path, const pipeline::PointCloud& cloud) {
  pcl::PointCloud<pcl::PointXYZ> out;
  out.width = static_cast<std::uint32_t>(cloud.width);
  out.height = static_cast<std::uint32_t>(cloud.height);
  out.is_dense = false;
  out.resize(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) out[i].getVector3fMap() = cloud.points[i] * 1e3f;
  out.width = static_cast<std::uint32_t>(cloud.width);
  out.height = static_cast<std::uint32_t>(cloud.height);
  const std::string ext = extensionOf(path);
  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);
  int rc = -1;
  if (ext == ".pcd") {
    rc = pcl::io::savePCDFileBinary(path, out);
  } else if (ext == ".ply") {
    // PLY has no organization: keep the valid points only.
    pcl::PointCloud<pcl::PointXYZ> valid;
    for (const auto& p : out)
      if (std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z)) valid.push_back(p);
    rc = pcl::io::savePLYFileASCII(path, valid);
  } else {
    throw CliError(path + ": cannot write '" + ext + "' (use .pcd, .ply or .png)");
  }
  if (rc < 0) throw CliError(path + ": writing the cloud failed");
}

void writeDepthPng(const std::string& path, const pipeline::PointCloud& cloud,
                   double depth_scale_mm) {
  if (!cloud.organized() || !cloud.intrinsics)
    throw CliError(path + ": a depth PNG needs an organized cloud with intrinsics");
  cv::Mat img(cloud.height, cloud.width, CV_16UC1, cv::Scalar(0));
  for (int r = 0; r < cloud.height; ++r)
    for (int c = 0; c < cloud.width; ++c) {
      const Eigen::Vector3f& p = cloud.at(r, c);
      if (!pipeline::isValidPoint(p)) continue;
      const double counts = std::round(p.z() * 1e3 / depth_scale_mm);
      if (counts >= 1.0 && counts <= 65535.0) img.at<std::uint16_t>(r, c) = static_cast<std::uint16_t>(counts);
    }
  if (!cv::imwrite(path, img)) throw CliError(path + ": writing the PNG failed");
  scenarios::DepthIntrinsicsFile k;
  k.intrinsics = *cloud.intrinsics;
  k.width = cloud.width;
  k.height = cloud.height;
  k.depth_scale_m = depth_scale_mm * 1e-3;
  scenarios::saveDepthIntrinsicsFile(fs::path(path).replace_extension(".yaml").string(), k);
}

}  // namespace billetmark::app
