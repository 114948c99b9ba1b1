// The paper's face extractor (Fig. 6) with PCL: CropBox, NormalEstimation (normals and
// curvature), RegionGrowing, SACSegmentation RANSAC plane per face. The only translation unit of
// the pipeline that includes PCL.
#include <pcl/features/normal_3d.h>
#include <pcl/filters/crop_box.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/region_growing.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <cmath>

#include "face_common.hpp"

namespace billetmark::pipeline::detail {
namespace {

constexpr double kPi = 3.14159265358979323846;

class PaperFaceExtractor final : public FaceExtractor {
 public:
  explicit PaperFaceExtractor(const FaceExtractionConfig& c) : c_(c) {}
  FaceExtractionMethod method() const override { return FaceExtractionMethod::kPaper; }

  FaceExtractionResult extract(const PointCloud& input) const override {
    FaceExtractionResult r;
    r.method = FaceExtractionMethod::kPaper;
    if (!checkInput(input, c_, r)) return r;
    StepClock clock(r);
    // The edge stage walks pixel rows, so an unorganized cloud is gridded first, as in `fast`.
    PointCloud regridded;
    if (!input.organized()) regridded = organize(input);
    const PointCloud& cloud = input.organized() ? input : regridded;
    if (!cloud.organized()) {
      fail(r, FaceExtractionStatus::kNoCloud, "the cloud cannot be organized");
      return r;
    }

    pcl::PointCloud<pcl::PointXYZ>::Ptr full(new pcl::PointCloud<pcl::PointXYZ>);
    full->width = static_cast<std::uint32_t>(cloud.width);
    full->height = static_cast<std::uint32_t>(cloud.height);
    full->is_dense = false;
    full->points.resize(cloud.points.size());
    for (std::size_t i = 0; i < cloud.points.size(); ++i)
      full->points[i].getVector3fMap() = cloud.points[i];

    // Crop box.
    pcl::CropBox<pcl::PointXYZ> box;
    box.setInputCloud(full);
    box.setMin(Eigen::Vector4f(static_cast<float>(c_.crop_x_min_m), static_cast<float>(-c_.crop_y_half_m),
                               static_cast<float>(c_.crop_z_min_m), 1.0f));
    box.setMax(Eigen::Vector4f(static_cast<float>(c_.crop_x_max_m), static_cast<float>(c_.crop_y_half_m),
                               static_cast<float>(c_.crop_z_max_m), 1.0f));
    pcl::Indices kept;  // indices into the organized frame
    box.filter(kept);
    pcl::PointCloud<pcl::PointXYZ>::Ptr cropped(new pcl::PointCloud<pcl::PointXYZ>);
    pcl::copyPointCloud(*full, kept, *cropped);
    r.cropped_points = static_cast<int>(kept.size());
    clock.lap("crop_box");
    if (kept.empty()) {
      fail(r, FaceExtractionStatus::kEmptyCrop, "no valid point inside the crop box");
      return r;
    }

    // Normals and curvature.
    pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
    pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
    pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
    ne.setInputCloud(cropped);
    ne.setSearchMethod(tree);
    ne.setKSearch(c_.normal_neighbours);
    ne.setViewPoint(0.0f, 0.0f, 0.0f);  // flip normals toward the camera
    ne.compute(*normals);
    clock.lap("normals");

    // Region growing.
    pcl::RegionGrowing<pcl::PointXYZ, pcl::Normal> rg;
    rg.setMinClusterSize(c_.min_region_points);
    rg.setMaxClusterSize(std::numeric_limits<int>::max());
    rg.setSearchMethod(tree);
    rg.setNumberOfNeighbours(static_cast<unsigned>(c_.region_neighbours));
    rg.setInputCloud(cropped);
    rg.setInputNormals(normals);
    rg.setSmoothnessThreshold(static_cast<float>(c_.paper_smoothness_deg * kPi / 180.0));
    rg.setCurvatureThreshold(static_cast<float>(c_.curvature_threshold));
    std::vector<pcl::PointIndices> clusters;
    rg.extract(clusters);
    std::vector<Region> regions(clusters.size());
    for (std::size_t k = 0; k < clusters.size(); ++k) {
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (auto i : clusters[k].indices) {
        const auto& n = (*normals)[static_cast<std::size_t>(i)];
        if (std::isfinite(n.normal_x)) sum += Eigen::Vector3d(n.normal_x, n.normal_y, n.normal_z);
        regions[k].pixels.push_back(static_cast<int>(kept[static_cast<std::size_t>(i)]));
      }
      regions[k].mean_normal = sum.normalized();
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

    // RANSAC plane per face (SACSegmentation, coefficients refined on the inliers).
    std::vector<int> inliers[2];
    FaceFit* fits[2] = {&r.a, &r.b};
    const int picked[2] = {ia, ib};
    for (int f = 0; f < 2; ++f) {
      FaceFit& fit = *fits[f];
      pcl::IndicesPtr members(new pcl::Indices);
      for (auto i : clusters[static_cast<std::size_t>(picked[f])].indices) members->push_back(i);
      fit.region_points = static_cast<int>(members->size());
      pcl::SACSegmentation<pcl::PointXYZ> seg;
      seg.setOptimizeCoefficients(true);
      seg.setModelType(pcl::SACMODEL_PLANE);
      seg.setMethodType(pcl::SAC_RANSAC);
      seg.setDistanceThreshold(c_.ransac_distance_m);
      seg.setMaxIterations(c_.ransac_iterations);
      seg.setInputCloud(cropped);
      seg.setIndices(members);
      pcl::PointIndices plane_inliers;
      pcl::ModelCoefficients coeffs;
      seg.segment(plane_inliers, coeffs);
      bool ok = coeffs.values.size() == 4;
      if (ok) {
        Eigen::Vector3d n(coeffs.values[0], coeffs.values[1], coeffs.values[2]);
        double off = coeffs.values[3];
        const double len = n.norm();
        ok = len > 0.0;
        if (ok) {
          n /= len, off /= len;
          if (n.z() > 0.0) n = -n, off = -off;
          fit.plane.normal = n;
          fit.plane.offset_m = off;
        }
      }
      for (auto i : plane_inliers.indices) inliers[f].push_back(static_cast<int>(kept[static_cast<std::size_t>(i)]));
      fit.inliers = static_cast<int>(inliers[f].size());
      double sq = 0.0;
      for (int i : inliers[f]) {
        const double d = fit.plane.signedDistance(cloud.points[i].cast<double>());
        sq += d * d;
      }
      fit.rms_m = inliers[f].empty() ? 0.0 : std::sqrt(sq / inliers[f].size());
      if (!ok || fit.inliers < c_.min_face_inliers) {
        fail(r, FaceExtractionStatus::kTooFewInliers,
             std::string("face ") + (f == 0 ? "A" : "B") + ": " + std::to_string(fit.inliers) +
                 " plane inliers of " + std::to_string(members->size()) + " region points (need " +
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
  FaceExtractionConfig c_;
};

}  // namespace

std::unique_ptr<FaceExtractor> makePaperFaceExtractor(const FaceExtractionConfig& config) {
  return std::make_unique<PaperFaceExtractor>(config);
}

}  // namespace billetmark::pipeline::detail
