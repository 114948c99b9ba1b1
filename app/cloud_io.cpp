// The only translation unit of the app that includes PCL (its PCD and PLY readers).
#include "cloud_io.hpp"

#include <pcl/console/print.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <vector>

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
  if (z.empty()) throw CloudReadError("no_cloud", path + ": the cloud has no valid (finite) point");
  std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2), z.end());
  const double median = z[z.size() / 2];
  std::ostringstream os;
  if (median < o.min_plausible_depth_mm) {
    os << path << ": median depth is " << median << " in file units; Billetmark reads clouds in "
       << "millimetres (this looks like metres: scale it by 1000)";
    throw CloudReadError("unreadable_cloud", os.str());
  }
  if (median > o.max_plausible_depth_mm) {
    os << path << ": median depth is " << median << " in file units, beyond "
       << o.max_plausible_depth_mm << " mm: the cloud is not in millimetres";
    throw CloudReadError("unreadable_cloud", os.str());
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
  if (img.empty()) throw CloudReadError("unreadable_cloud", path + ": cannot read the image (missing or corrupt PNG)");
  if (img.type() != CV_16UC1)
    throw CloudReadError("unreadable_cloud", path + ": a depth PNG must be 16-bit single-channel (Z16)");
  const std::string ipath =
      o.intrinsics_path.empty() ? fs::path(path).replace_extension(".yaml").string()
                                : o.intrinsics_path;
  if (!fs::exists(ipath))
    throw CloudReadError("unreadable_cloud", path + ": a depth PNG needs its intrinsics file (" + ipath +
                   " not found; pass --intrinsics)");
  const scenarios::DepthIntrinsicsFile k = scenarios::loadDepthIntrinsicsFile(ipath);
  if ((k.width && k.width != img.cols) || (k.height && k.height != img.rows))
    throw CloudReadError("unreadable_cloud", ipath + ": intrinsics are for " + std::to_string(k.width) + " x " +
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

/// PCL's reader takes some files that are not PCD at all (an empty file, a line of text) and
/// crashes on them: the header is checked first, up to its DATA line.
void checkPcdHeader(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw CloudReadError("unreadable_cloud", path + ": cannot open the file");
  auto bad = [&](const std::string& why) {
    throw CloudReadError("unreadable_cloud", path + ": not a PCD file (" + why + ")");
  };
  std::map<std::string, std::vector<std::string>> fields;
  const std::vector<std::string> known = {"VERSION", "FIELDS", "SIZE",   "TYPE", "COUNT",
                                          "WIDTH",   "HEIGHT", "VIEWPOINT", "POINTS", "DATA"};
  std::string line;
  int n = 0;
  bool any = false;
  while (std::getline(in, line)) {
    ++n;
    any = true;
    if (n > 64 || line.size() > 4096) bad("no DATA line in its first 64 lines");
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ls(line);
    std::string key;
    if (!(ls >> key) || key[0] == '#') continue;
    if (std::find(known.begin(), known.end(), key) == known.end())
      bad("line " + std::to_string(n) + " starts with '" + key.substr(0, 40) + "', not a PCD header field");
    std::vector<std::string>& v = fields[key];
    for (std::string t; ls >> t;) v.push_back(t);
    if (v.empty()) bad("its " + key + " line has no value");
    if (key == "DATA") break;
  }
  if (!any) bad("the file is empty");
  for (const char* k : {"FIELDS", "SIZE", "TYPE", "DATA"})
    if (!fields.count(k)) bad(std::string("its header has no ") + k + " line");
  if (!fields.count("WIDTH") && !fields.count("POINTS")) bad("its header has neither a WIDTH nor a POINTS line");
  const auto& f = fields["FIELDS"];
  for (const char* c : {"x", "y", "z"})
    if (std::find(f.begin(), f.end(), c) == f.end()) bad(std::string("its FIELDS have no ") + c);
  for (const char* k : {"SIZE", "TYPE", "COUNT"})
    if (fields.count(k) && fields[k].size() != f.size())
      bad(std::string("its ") + k + " has " + std::to_string(fields[k].size()) + " values for " +
          std::to_string(f.size()) + " FIELDS");
  const std::string& data = fields["DATA"].front();
  if (data != "ascii" && data != "binary" && data != "binary_compressed")
    bad("DATA '" + data.substr(0, 40) + "' is none of ascii, binary, binary_compressed");
  auto count = [&](const char* k) -> long long {
    if (!fields.count(k)) return -1;
    const std::string& t = fields[k].front();
    char* end = nullptr;
    const long long v = std::strtoll(t.c_str(), &end, 10);
    if (end == t.c_str() || *end != '\0' || v < 0) bad(std::string("its ") + k + " is not a count: '" + t.substr(0, 40) + "'");
    return v;
  };
  const long long width = count("WIDTH"), height = count("HEIGHT"), points = count("POINTS");
  if (width == 0 || height == 0 || points == 0) throw CloudReadError("no_cloud", path + ": the cloud is empty (0 points)");
}

}  // namespace

pipeline::PointCloud readCloud(const std::string& path, const CloudReadOptions& options) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw CloudReadError("unreadable_cloud", path + ": no such file");
  const std::string ext = extensionOf(path);
  if (ext == ".png") return readPng(path, options);
  if (ext != ".pcd" && ext != ".ply")
    throw CloudReadError("unreadable_cloud", path + ": unknown cloud format '" + ext + "' (use .pcd, .ply or a 16-bit .png)");

  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);  // errors are reported below, once
  if (ext == ".pcd") checkPcdHeader(path);
  pcl::PointCloud<pcl::PointXYZ> raw;
  int rc = -1;
  try {
    rc = ext == ".pcd" ? pcl::io::loadPCDFile(path, raw) : pcl::io::loadPLYFile(path, raw);
  } catch (const std::exception& e) {
    throw CloudReadError("unreadable_cloud", path + ": corrupt " + ext.substr(1) + " file (" + e.what() + ")");
  }
  if (rc < 0)
    throw CloudReadError("unreadable_cloud", path + ": not a readable " + ext.substr(1) + " file (corrupt or truncated)");
  if (raw.empty()) throw CloudReadError("no_cloud", path + ": the cloud is empty");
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
  if (ext != ".pcd" && ext != ".ply") throw CliError(path + ": cannot write '" + ext + "' (use .pcd, .ply or .png)");
  std::error_code ec;
  const fs::path dir = fs::path(path).has_parent_path() ? fs::path(path).parent_path() : fs::path(".");
  if (!fs::is_directory(dir, ec)) throw CliError(path + ": cannot write: the folder " + dir.string() + " does not exist");
  try {
    if (ext == ".pcd") {
      rc = pcl::io::savePCDFileBinary(path, out);
    } else {
      // PLY has no organization: keep the valid points only.
      pcl::PointCloud<pcl::PointXYZ> valid;
      for (const auto& p : out)
        if (std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z)) valid.push_back(p);
      rc = pcl::io::savePLYFileASCII(path, valid);
    }
  } catch (const std::exception& e) {  // PCL's writers throw when the file cannot be opened
    throw CliError(path + ": cannot write the cloud (" + e.what() + ")");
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
