// PCL peer of teletwin's sphere fit, run by bench/bench_perception.py on the same PCD files.
//
// usage: pcl_sphere LIST THRESHOLD_M RADIUS_MIN_M RADIUS_MAX_M ROR_RADIUS_M ROR_K REPEATS SEED
// LIST holds one PCD path per line. For each file: RadiusOutlierRemoval (k neighbours within r)
// then SACSegmentation (SACMODEL_SPHERE, SAC_RANSAC, probability 0.99 so the iteration count
// adapts as PCL's RANSAC does, cap 100000, coefficients optimised on the inliers). Timing is
// in-process (file reading excluded), median of REPEATS runs. One JSON object per line.
#include <pcl/filters/radius_outlier_removal.h>
#include <pcl/io/pcd_io.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

static double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

int main(int argc, char** argv) {
  if (argc != 9) {
    std::fprintf(stderr,
                 "usage: %s LIST THRESHOLD_M RADIUS_MIN_M RADIUS_MAX_M ROR_RADIUS_M ROR_K "
                 "REPEATS SEED\n",
                 argv[0]);
    return 2;
  }
  const double threshold = std::atof(argv[2]);
  const double rmin = std::atof(argv[3]);
  const double rmax = std::atof(argv[4]);
  const double ror_r = std::atof(argv[5]);
  const int ror_k = std::atoi(argv[6]);
  const int repeats = std::max(1, std::atoi(argv[7]));
  std::srand(static_cast<unsigned>(std::atoi(argv[8])));  // PCL's RANSAC draws from rand()
  std::ifstream list(argv[1]);
  std::string path;
  while (std::getline(list, path)) {
    if (path.empty()) continue;
    pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
    if (pcl::io::loadPCDFile<pcl::PointXYZ>(path, *cloud) != 0) {
      std::printf("{\"file\": \"%s\", \"error\": \"cannot read\"}\n", path.c_str());
      continue;
    }
    std::vector<double> t_ror, t_sac, t_total;
    pcl::ModelCoefficients coef;
    pcl::PointIndices inliers;
    std::size_t kept = 0;
    for (int rep = 0; rep < repeats; ++rep) {
      auto t0 = std::chrono::steady_clock::now();
      pcl::PointCloud<pcl::PointXYZ>::Ptr filtered(new pcl::PointCloud<pcl::PointXYZ>);
      pcl::RadiusOutlierRemoval<pcl::PointXYZ> ror;
      ror.setInputCloud(cloud);
      ror.setRadiusSearch(ror_r);
      ror.setMinNeighborsInRadius(ror_k);
      ror.filter(*filtered);
      auto t1 = std::chrono::steady_clock::now();
      pcl::SACSegmentation<pcl::PointXYZ> seg;
      seg.setOptimizeCoefficients(true);
      seg.setModelType(pcl::SACMODEL_SPHERE);
      seg.setMethodType(pcl::SAC_RANSAC);
      seg.setDistanceThreshold(threshold);
      seg.setRadiusLimits(rmin, rmax);
      seg.setProbability(0.99);
      seg.setMaxIterations(100000);
      seg.setInputCloud(filtered);
      seg.segment(inliers, coef);
      auto t2 = std::chrono::steady_clock::now();
      kept = filtered->size();
      t_ror.push_back(std::chrono::duration<double>(t1 - t0).count());
      t_sac.push_back(std::chrono::duration<double>(t2 - t1).count());
      t_total.push_back(std::chrono::duration<double>(t2 - t0).count());
    }
    if (coef.values.size() != 4) {
      std::printf("{\"file\": \"%s\", \"error\": \"no sphere\", \"kept\": %zu}\n", path.c_str(),
                  kept);
      continue;
    }
    std::printf(
        "{\"file\": \"%s\", \"center\": [%.9g, %.9g, %.9g], \"radius\": %.9g, \"inliers\": %zu, "
        "\"kept\": %zu, \"ror_s\": %.9g, \"sac_s\": %.9g, \"total_s\": %.9g}\n",
        path.c_str(), coef.values[0], coef.values[1], coef.values[2], coef.values[3],
        inliers.indices.size(), kept, median(t_ror), median(t_sac), median(t_total));
    std::fflush(stdout);
  }
  return 0;
}
