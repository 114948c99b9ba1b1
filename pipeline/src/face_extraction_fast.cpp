// The fast face extractor: the same steps as Fig. 6, done on the organized pixel grid.
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>

#include "face_common.hpp"

namespace billetmark::pipeline::detail {
namespace {

constexpr double kPi = 3.14159265358979323846;

/// The pixel rectangle that can hold crop-box points: rows and columns bounded through the
/// intrinsics (known or fitted); the whole frame when there are none.
struct PixelWindow {
  int row_begin = 0, row_end = 0, col_begin = 0, col_end = 0;
};

PixelWindow cropWindow(const PointCloud& cloud, const FaceExtractionConfig& c) {
  PixelWindow w{0, cloud.height, 0, cloud.width};
  std::optional<PinholeIntrinsics> k = cloud.intrinsics;
  if (!k) k = fitIntrinsics(cloud);
  if (!k) return w;
  // |y| <= h at depth z >= z_min maps to |v - cy| <= fy h / z_min; likewise for x.
  const double margin = 2.0;
  const double v0 = k->cy_px - k->fy_px * c.crop_y_half_m / c.crop_z_min_m - margin;
  const double v1 = k->cy_px + k->fy_px * c.crop_y_half_m / c.crop_z_min_m + margin;
  const double u0 = k->cx_px + k->fx_px * std::min(c.crop_x_min_m / c.crop_z_min_m,
                                                   c.crop_x_min_m / c.crop_z_max_m) - margin;
  const double u1 = k->cx_px + k->fx_px * std::max(c.crop_x_max_m / c.crop_z_min_m,
                                                   c.crop_x_max_m / c.crop_z_max_m) + margin;
  auto clampi = [](double v, int lo, int hi) {
    return static_cast<int>(std::clamp(v, static_cast<double>(lo), static_cast<double>(hi)));
  };
  w.row_begin = clampi(std::floor(v0), 0, cloud.height);
  w.row_end = clampi(std::ceil(v1) + 1, 0, cloud.height);
  w.col_begin = clampi(std::floor(u0), 0, cloud.width);
  w.col_end = clampi(std::ceil(u1) + 1, 0, cloud.width);
  return w;
}

class FastFaceExtractor final : public FaceExtractor {
 public:
  explicit FastFaceExtractor(const FaceExtractionConfig& c) : c_(c) {}
  FaceExtractionMethod method() const override { return FaceExtractionMethod::kFast; }

  FaceExtractionResult extract(const PointCloud& input) const override {
    FaceExtractionResult r;
    r.method = FaceExtractionMethod::kFast;
    if (!checkInput(input, c_, r)) return r;
    StepClock clock(r);
    PointCloud regridded;
    if (!input.organized()) regridded = organize(input);
    const PointCloud& cloud = input.organized() ? input : regridded;
    if (!cloud.organized()) {
      fail(r, FaceExtractionStatus::kNoCloud, "the cloud cannot be organized");
      return r;
    }

    // Crop box, in image space first, then per point.
    const PixelWindow win = cropWindow(cloud, c_);
    const int W = cloud.width;
    const int ww = win.col_end - win.col_begin, wh = win.row_end - win.row_begin;
    std::vector<std::uint8_t> in_box(static_cast<std::size_t>(std::max(0, ww * wh)), 0);
    auto local = [&](int row, int col) { return (row - win.row_begin) * ww + (col - win.col_begin); };
    for (int row = win.row_begin; row < win.row_end; ++row) {
      for (int col = win.col_begin; col < win.col_end; ++col) {
        if (insideCropBox(cloud.at(row, col), c_)) {
          in_box[local(row, col)] = 1;
          ++r.cropped_points;
        }
      }
    }
    clock.lap("crop");
    if (r.cropped_points == 0) {
      fail(r, FaceExtractionStatus::kEmptyCrop, "no valid point inside the crop box");
      return r;
    }

    // Normals from the depth image: the cross product of central differences s pixels apart.
    const int s = c_.normal_step_px;
    std::vector<Eigen::Vector3f> normal(in_box.size(), Eigen::Vector3f::Zero());
    std::vector<std::uint8_t> has_normal(in_box.size(), 0);
    const float jump = static_cast<float>(c_.max_depth_jump_m);
    for (int row = std::max(win.row_begin, s); row < std::min(win.row_end, cloud.height - s); ++row) {
      for (int col = std::max(win.col_begin, s); col < std::min(win.col_end, W - s); ++col) {
        const int li = local(row, col);
        if (!in_box[li]) continue;
        const Eigen::Vector3f &l = cloud.at(row, col - s), &rt = cloud.at(row, col + s);
        const Eigen::Vector3f &up = cloud.at(row - s, col), &dn = cloud.at(row + s, col);
        if (!isValidPoint(l) || !isValidPoint(rt) || !isValidPoint(up) || !isValidPoint(dn)) continue;
        if (std::abs(rt.z() - l.z()) > jump || std::abs(dn.z() - up.z()) > jump) continue;
        Eigen::Vector3f n = (rt - l).cross(dn - up);
        const float len = n.norm();
        if (!(len > 0.0f)) continue;
        n /= len;
        if (n.z() > 0.0f) n = -n;  // toward the camera
        normal[li] = n;
        has_normal[li] = 1;
      }
    }
    clock.lap("normals");

    // Region growing on the pixel grid (4-neighbours): a pixel joins when its normal lies within
    // region_angle_deg of the region's running mean normal and its depth is continuous.
    const float cos_join = static_cast<float>(std::cos(c_.region_angle_deg * kPi / 180.0));
    std::vector<int> label(in_box.size(), -1);
    std::vector<Region> regions;
    std::vector<int> queue;
    queue.reserve(in_box.size());
    for (int seed = 0; seed < static_cast<int>(in_box.size()); ++seed) {
      if (!has_normal[seed] || label[seed] >= 0) continue;
      const int id = static_cast<int>(regions.size());
      Eigen::Vector3f sum = normal[seed];
      Eigen::Vector3f mean = sum;
      queue.clear();
      queue.push_back(seed);
      label[seed] = id;
      for (std::size_t head = 0; head < queue.size(); ++head) {
        const int li = queue[head];
        const int lr = li / ww, lc = li % ww;
        const float z = cloud.at(lr + win.row_begin, lc + win.col_begin).z();
        const int nbr[4] = {lc > 0 ? li - 1 : -1, lc + 1 < ww ? li + 1 : -1,
                            lr > 0 ? li - ww : -1, lr + 1 < wh ? li + ww : -1};
        for (int nb : nbr) {
          if (nb < 0 || !has_normal[nb] || label[nb] >= 0) continue;
          if (normal[nb].dot(mean) < cos_join) continue;
          const float zn = cloud.at(nb / ww + win.row_begin, nb % ww + win.col_begin).z();
          if (std::abs(zn - z) > jump) continue;
          label[nb] = id;
          queue.push_back(nb);
          sum += normal[nb];
          if ((queue.size() & 63u) == 0) mean = sum.normalized();
        }
      }
      Region reg;
      reg.mean_normal = sum.cast<double>().normalized();
      if (static_cast<int>(queue.size()) >= c_.min_region_points) {
        reg.pixels.reserve(queue.size());
        for (int li : queue)
          reg.pixels.push_back((li / ww + win.row_begin) * W + li % ww + win.col_begin);
      }
      regions.push_back(std::move(reg));
    }
    clock.lap("region_growing");

    const auto [ia, ib] = assignFaces(regions, c_);
    if (ia < 0 || ib < 0) {
      fail(r, FaceExtractionStatus::kFaceMissing,
           std::string("no region with the orientation of face ") + (ia < 0 ? "A" : "B") +
               " (within " + std::to_string(static_cast<int>(c_.max_face_tilt_deg)) +
               " deg of nominal): the face is not in view or not visible");
      return r;
    }

    // RANSAC per face on a sample of its region, then least squares on all region inliers.
    std::vector<int> inliers[2];
    FaceFit* fits[2] = {&r.a, &r.b};
    const int picked[2] = {ia, ib};
    for (int f = 0; f < 2; ++f) {
      const std::vector<int>& px = regions[picked[f]].pixels;
      FaceFit& fit = *fits[f];
      fit.region_points = static_cast<int>(px.size());
      if (!ransacPlane(cloud, px, fit.plane) || !refinePlane(cloud, px, c_, fit, inliers[f]) ||
          fit.inliers < c_.min_face_inliers) {
        fail(r, FaceExtractionStatus::kTooFewInliers,
             std::string("face ") + (f == 0 ? "A" : "B") + ": " + std::to_string(fit.inliers) +
                 " plane inliers of " + std::to_string(px.size()) + " region points (need " +
                 std::to_string(c_.min_face_inliers) + ")");
        return r;
      }
      fit.found = true;
    }
    clock.lap("ransac");
    finishFaces(cloud, inliers[0], inliers[1], c_, r);
    clock.lap("edges");
    return r;
  }

 private:
  /// Best-of-N three-point planes scored on a fixed sample of the region.
  bool ransacPlane(const PointCloud& cloud, const std::vector<int>& px, Plane& best) const {
    std::mt19937 rng(c_.ransac_seed);
    const std::size_t n = std::min<std::size_t>(px.size(), c_.ransac_sample_points);
    std::vector<Eigen::Vector3d> sample(n);
    const double stride = static_cast<double>(px.size()) / static_cast<double>(n);
    for (std::size_t i = 0; i < n; ++i)
      sample[i] = cloud.points[px[static_cast<std::size_t>(i * stride)]].cast<double>();
    int best_count = -1;
    for (int it = 0; it < c_.ransac_iterations; ++it) {
      const Eigen::Vector3d& p0 = sample[rng() % n];
      const Eigen::Vector3d& p1 = sample[rng() % n];
      const Eigen::Vector3d& p2 = sample[rng() % n];
      Eigen::Vector3d nrm = (p1 - p0).cross(p2 - p0);
      const double len = nrm.norm();
      if (!(len > 1e-12)) continue;
      nrm /= len;
      if (nrm.z() > 0.0) nrm = -nrm;
      const double off = -nrm.dot(p0);
      int count = 0;
      for (const auto& p : sample) count += std::abs(nrm.dot(p) + off) <= c_.ransac_distance_m;
      if (count > best_count) {
        best_count = count;
        best.normal = nrm;
        best.offset_m = off;
      }
    }
    return best_count >= 3;
  }

  FaceExtractionConfig c_;
};

}  // namespace

std::unique_ptr<FaceExtractor> makeFastFaceExtractor(const FaceExtractionConfig& config) {
  return std::make_unique<FastFaceExtractor>(config);
}

}  // namespace billetmark::pipeline::detail
