// PCL's cylinder stage of the cylinder-segmentation tutorial taken apart, for
// bench/bench_perception.py's cylinder check (issue 15): which hypothesis PCL's RANSAC keeps,
// on which inliers it refines, and what its refinement reaches.
//
// usage:
//   pcl_cylinder_stages split FILE NORMALS(kdtree|integral) OUT PERMUTE_SEED
//     The tutorial up to the cylinder (as pcl_cylinder: pass-through, normals, the normal-weighted
//     plane, the plane removed), then PCL's cylinder step run by hand with the same classes that
//     SACSegmentationFromNormals builds (SampleConsensusModelCylinder, weight 0.1, radius 0–0.1 m;
//     RandomSampleConsensus, threshold 0.05 m, 10,000 iterations, probability 0.99). Writes
//     OUT.rest (N × 6 float32: x y z nx ny nz, the cloud after the plane) and OUT.inliers (int32
//     indices into it: the RANSAC hypothesis's inliers, which optimizeModelCoefficients
//     refines on). PERMUTE_SEED ≥ 0 shuffles the rest cloud (std::mt19937) before the RANSAC:
//     PCL's model draws its samples from a generator seeded 12345 that cannot be reseeded from
//     outside, so a permutation is how its RANSAC is run on other draws; the files are written
//     in the permuted order.
//   pcl_cylinder_stages refine REST INLIERS c0 … c6
//     PCL's own optimizeModelCoefficients (float Levenberg–Marquardt, numerical derivatives, on
//     d² − r²) on the given points and indices from the given coefficients, and the same
//     objective minimised in double with tight tolerances (is float LM at the optimum?).
// Both print one JSON line.
#include <pcl/features/integral_image_normal.h>
#include <pcl/features/normal_3d.h>
#include <pcl/filters/extract_indices.h>
#include <pcl/filters/passthrough.h>
#include <pcl/io/pcd_io.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/sample_consensus/ransac.h>
#include <pcl/sample_consensus/sac_model_cylinder.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <unsupported/Eigen/NonLinearOptimization>
#include <unsupported/Eigen/NumericalDiff>

#include <algorithm>
#include <cstring>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <numeric>
#include <random>
#include <string>
#include <vector>

using Cyl = pcl::SampleConsensusModelCylinder<pcl::PointXYZ, pcl::Normal>;

// PCL 1.13's SampleConsensusModelCylinder::OptimizationFunctor (sac_model_cylinder.h), in the
// scalar type T: residual sqrPointToLineDistance(p, a, u) − r² of each point.
template <typename T>
struct Algebraic {
  using Scalar = T;
  using InputType = Eigen::Matrix<T, Eigen::Dynamic, 1>;
  using ValueType = Eigen::Matrix<T, Eigen::Dynamic, 1>;
  using JacobianType = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic>;
  enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
  const std::vector<Eigen::Matrix<T, 3, 1>>* pts;
  int inputs() const { return 7; }
  int values() const { return static_cast<int>(pts->size()); }
  int operator()(const InputType& x, ValueType& f) const {
    const Eigen::Matrix<T, 3, 1> a(x[0], x[1], x[2]), u(x[3], x[4], x[5]);
    for (int i = 0; i < values(); ++i)
      f[i] = u.cross(a - (*pts)[i]).squaredNorm() / u.squaredNorm() - x[6] * x[6];
    return 0;
  }
};

static void print_vec(const char* name, const Eigen::VectorXf& v) {
  std::printf(", \"%s\": [", name);
  for (int i = 0; i < v.size(); ++i) std::printf("%s%.9g", i ? ", " : "", v[i]);
  std::printf("]");
}

template <typename T>
static Eigen::Matrix<T, Eigen::Dynamic, 1> lm(const std::vector<Eigen::Vector3f>& all,
                                             const pcl::Indices& idx, const Eigen::VectorXf& x0,
                                             bool tight, int* info, int* nfev) {
  std::vector<Eigen::Matrix<T, 3, 1>> pts;
  for (auto i : idx) pts.push_back(all[i].cast<T>());
  Algebraic<T> f{&pts};
  Eigen::NumericalDiff<Algebraic<T>> nd(f);
  Eigen::LevenbergMarquardt<Eigen::NumericalDiff<Algebraic<T>>, T> solver(nd);
  if (tight) {
    solver.parameters.ftol = solver.parameters.xtol = T(1e-15);
    solver.parameters.maxfev = 100000;
  }
  Eigen::Matrix<T, Eigen::Dynamic, 1> x = x0.cast<T>();
  *info = static_cast<int>(solver.minimize(x));
  *nfev = static_cast<int>(solver.nfev);
  return x;
}

static int refine(const char* rest_path, const char* inl_path, char** coeffs) {
  std::ifstream rf(rest_path, std::ios::binary | std::ios::ate), inf(inl_path, std::ios::binary);
  std::vector<char> rawi((std::istreambuf_iterator<char>(inf)), {});
  const std::size_t bytes = static_cast<std::size_t>(rf.tellg());
  rf.seekg(0);
  std::vector<float> buf(bytes / sizeof(float));
  rf.read(reinterpret_cast<char*>(buf.data()), static_cast<std::streamsize>(bytes));
  const std::size_t n = buf.size() / 6;
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
  std::vector<Eigen::Vector3f> pts;
  for (std::size_t i = 0; i < n; ++i) {
    const float* r = &buf[6 * i];
    cloud->push_back(pcl::PointXYZ(r[0], r[1], r[2]));
    normals->push_back(pcl::Normal(r[3], r[4], r[5]));
    pts.emplace_back(r[0], r[1], r[2]);
  }
  pcl::Indices idx(rawi.size() / sizeof(int));
  std::memcpy(idx.data(), rawi.data(), idx.size() * sizeof(int));
  Eigen::VectorXf c0(7);
  for (int k = 0; k < 7; ++k) c0[k] = std::strtof(coeffs[k], nullptr);
  Cyl model(cloud);
  model.setInputNormals(normals);
  model.setNormalDistanceWeight(0.1);
  model.setRadiusLimits(0.0, 0.1);
  Eigen::VectorXf c1;
  model.optimizeModelCoefficients(idx, c0, c1);
  int info_f, nfev_f, info_d, nfev_d;
  const Eigen::VectorXf xf = lm<float>(pts, idx, c0, false, &info_f, &nfev_f);
  const Eigen::VectorXd xd = lm<double>(pts, idx, c0, true, &info_d, &nfev_d);
  std::printf("{\"points\": %zu, \"inliers\": %zu", n, idx.size());
  print_vec("start", c0);
  print_vec("pcl_refined", c1);
  print_vec("float_lm", xf);
  std::printf(", \"float_lm_info\": %d, \"float_lm_nfev\": %d", info_f, nfev_f);
  print_vec("double_lm", xd.cast<float>());
  std::printf(", \"double_lm_radius\": %.12g, \"double_lm_info\": %d, \"double_lm_nfev\": %d}\n",
              xd[6], info_d, nfev_d);
  return 0;
}

static int split(const char* file, const std::string& method, const std::string& out,
                 int permute_seed) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  if (pcl::io::loadPCDFile<pcl::PointXYZ>(file, *cloud) != 0) {
    std::printf("{\"error\": \"cannot read %s\"}\n", file);
    return 1;
  }
  pcl::PointCloud<pcl::PointXYZ>::Ptr filtered(new pcl::PointCloud<pcl::PointXYZ>);
  pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
  pcl::PassThrough<pcl::PointXYZ> pass;
  pass.setInputCloud(cloud);
  pass.setFilterFieldName("z");
  pass.setFilterLimits(0, 1.5);
  if (method == "kdtree") {
    pass.filter(*filtered);
    pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>());
    pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
    ne.setSearchMethod(tree);
    ne.setInputCloud(filtered);
    ne.setKSearch(50);
    ne.compute(*normals);
  } else {
    pcl::Indices kept;
    pass.filter(kept);
    pcl::PointCloud<pcl::Normal> all;
    pcl::IntegralImageNormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
    ne.setNormalEstimationMethod(ne.COVARIANCE_MATRIX);
    ne.setNormalSmoothingSize(10.0f);
    ne.setMaxDepthChangeFactor(0.02f);
    ne.setInputCloud(cloud);
    ne.compute(all);
    for (auto i : kept) {
      if (std::isfinite(all[i].normal_x)) {
        filtered->push_back((*cloud)[i]);
        normals->push_back(all[i]);
      }
    }
  }
  pcl::SACSegmentationFromNormals<pcl::PointXYZ, pcl::Normal> seg;
  pcl::ModelCoefficients plane;
  pcl::PointIndices::Ptr plane_in(new pcl::PointIndices);
  seg.setOptimizeCoefficients(true);
  seg.setModelType(pcl::SACMODEL_NORMAL_PLANE);
  seg.setNormalDistanceWeight(0.1);
  seg.setMethodType(pcl::SAC_RANSAC);
  seg.setMaxIterations(100);
  seg.setDistanceThreshold(0.03);
  seg.setInputCloud(filtered);
  seg.setInputNormals(normals);
  seg.segment(*plane_in, plane);
  pcl::PointCloud<pcl::PointXYZ>::Ptr rest(new pcl::PointCloud<pcl::PointXYZ>);
  pcl::PointCloud<pcl::Normal>::Ptr rest_n(new pcl::PointCloud<pcl::Normal>);
  pcl::ExtractIndices<pcl::PointXYZ> extract;
  extract.setInputCloud(filtered);
  extract.setIndices(plane_in);
  extract.setNegative(true);
  extract.filter(*rest);
  pcl::ExtractIndices<pcl::Normal> extract_n;
  extract_n.setNegative(true);
  extract_n.setInputCloud(normals);
  extract_n.setIndices(plane_in);
  extract_n.filter(*rest_n);
  if (permute_seed >= 0) {
    std::vector<std::size_t> order(rest->size());
    std::iota(order.begin(), order.end(), 0);
    std::mt19937 gen(static_cast<unsigned>(permute_seed));
    std::shuffle(order.begin(), order.end(), gen);
    pcl::PointCloud<pcl::PointXYZ>::Ptr p2(new pcl::PointCloud<pcl::PointXYZ>);
    pcl::PointCloud<pcl::Normal>::Ptr n2(new pcl::PointCloud<pcl::Normal>);
    for (auto i : order) {
      p2->push_back((*rest)[i]);
      n2->push_back((*rest_n)[i]);
    }
    rest = p2;
    rest_n = n2;
  }
  std::ofstream rf(out + ".rest", std::ios::binary);
  for (std::size_t i = 0; i < rest->size(); ++i) {
    const float r[6] = {(*rest)[i].x, (*rest)[i].y, (*rest)[i].z,
                        (*rest_n)[i].normal_x, (*rest_n)[i].normal_y, (*rest_n)[i].normal_z};
    rf.write(reinterpret_cast<const char*>(r), sizeof r);
  }
  Cyl::Ptr model(new Cyl(rest));
  model->setInputNormals(rest_n);
  model->setNormalDistanceWeight(0.1);
  model->setRadiusLimits(0.0, 0.1);
  pcl::RandomSampleConsensus<pcl::PointXYZ> sac(model, 0.05);
  sac.setMaxIterations(10000);
  sac.computeModel();
  pcl::Indices inl0, inl1;
  Eigen::VectorXf c0, c1;
  sac.getInliers(inl0);
  sac.getModelCoefficients(c0);
  model->optimizeModelCoefficients(inl0, c0, c1);
  model->selectWithinDistance(c1, 0.05, inl1);
  std::ofstream inf(out + ".inliers", std::ios::binary);
  inf.write(reinterpret_cast<const char*>(inl0.data()),
            static_cast<std::streamsize>(inl0.size() * sizeof(int)));
  std::printf("{\"rest_points\": %zu, \"plane_inliers\": %zu, \"iterations\": %d", rest->size(),
              plane_in->indices.size(), sac.iterations_);
  print_vec("ransac", c0);
  std::printf(", \"ransac_inliers\": %zu", inl0.size());
  print_vec("refined", c1);
  std::printf(", \"refined_inliers\": %zu}\n", inl1.size());
  return 0;
}

int main(int argc, char** argv) {
  if (argc == 6 && std::string(argv[1]) == "split")
    return split(argv[2], argv[3], argv[4], std::atoi(argv[5]));
  if (argc == 11 && std::string(argv[1]) == "refine") return refine(argv[2], argv[3], argv + 4);
  std::fprintf(stderr,
               "usage: %s split FILE kdtree|integral OUT PERMUTE_SEED\n"
               "       %s refine REST INLIERS c0 c1 c2 c3 c4 c5 c6\n",
               argv[0], argv[0]);
  return 2;
}
