// dpod bench pnp: dpod's RANSAC-PnP against OpenCV's solvePnPRansac on identical synthetic
// correspondences (pose/synthetic.h: LineMOD camera, 100 mm object at 800 mm, Gaussian 1 px noise per axis,
// 30% outliers inside the object's bounding box), 150 iterations and a 1 px threshold for every method.
// Also times the pieces dpod writes itself instead of calling OpenCV, which is what justifies them.
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <string>
#include <vector>

#include "cli.h"
#include "pose/metrics.h"
#include "pose/ransac_pnp.h"
#include "pose/synthetic.h"

namespace {

using namespace dpod::pose;
using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  return error_stats(std::move(v)).median;
}

struct CvInput {
  std::vector<cv::Point3f> object;
  std::vector<cv::Point2f> image;
  cv::Mat K;
};

CvInput to_cv(const SyntheticScene& s) {
  CvInput in;
  for (size_t i = 0; i < s.correspondences.size(); ++i) {
    const auto& p = s.correspondences.points[i];
    const auto& q = s.correspondences.pixels[i];
    in.object.emplace_back(p.x(), p.y(), p.z());
    in.image.emplace_back(q.x(), q.y());
  }
  cv::eigen2cv(s.K, in.K);
  return in;
}

struct Estimate {
  bool ok = false;
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
};

Estimate run_opencv(const CvInput& in, int flags, int iterations, double threshold) {
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  Estimate e;
  e.ok = cv::solvePnPRansac(in.object, in.image, in.K, cv::noArray(), rvec, tvec, false, iterations,
                            float(threshold), 0.99, inliers, flags);
  if (e.ok) {
    cv::Mat Rm;
    cv::Rodrigues(rvec, Rm);
    cv::cv2eigen(Rm, e.R);
    e.t = Eigen::Vector3d(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
  }
  return e;
}

struct Row {
  int points;
  std::string method;
  double ms, rot_deg, trans_mm, success, ratio;
};

// The inlier correspondences of `s`.
std::vector<int> inlier_indices(const SyntheticScene& s) {
  std::vector<int> good;
  for (size_t i = 0; i < s.outlier.size(); ++i)
    if (!s.outlier[i]) good.push_back(int(i));
  return good;
}

// `calls` minimal samples: three random inlier correspondences each.
std::vector<std::array<int, 3>> minimal_samples(const std::vector<int>& good, int calls) {
  std::vector<std::array<int, 3>> samples(calls);
  uint64_t x = 12345;
  for (auto& smp : samples)
    for (int& k : smp)
      x = x * 6364136223846793005ull + 1442695040888963407ull, k = good[(x >> 33) % good.size()];
  return samples;
}

// The minimal solver: us per call and solutions per call, OpenCV's AP3P and dpod's.
struct P3pSpeed {
  double cv_us = 0, own_us = 0, cv_solutions = 0, own_solutions = 0;
};

P3pSpeed time_p3p(const SyntheticScene& s, const CvInput& in,
                  const std::vector<std::array<int, 3>>& samples) {
  const Eigen::Matrix3d Kinv = s.K.inverse();
  const double calls = double(samples.size());
  int cv_solutions = 0, own_solutions = 0;
  auto t0 = Clock::now();
  for (const auto& smp : samples) {
    std::vector<cv::Point3f> o = {in.object[smp[0]], in.object[smp[1]], in.object[smp[2]]};
    std::vector<cv::Point2f> im = {in.image[smp[0]], in.image[smp[1]], in.image[smp[2]]};
    std::vector<cv::Mat> rv, tv;
    cv_solutions += cv::solveP3P(o, im, in.K, cv::noArray(), rv, tv, cv::SOLVEPNP_AP3P);
  }
  P3pSpeed r;
  r.cv_us = 1000 * ms_since(t0) / calls;
  t0 = Clock::now();
  for (const auto& smp : samples) {
    std::array<Eigen::Vector3d, 3> rays, pts;
    for (int k = 0; k < 3; ++k) {
      rays[k] = (Kinv * s.correspondences.pixels[smp[k]].cast<double>().homogeneous()).normalized();
      pts[k] = s.correspondences.points[smp[k]].cast<double>();
    }
    std::array<PoseHypothesis, 4> sols;
    own_solutions += solve_p3p(rays, pts, sols);
  }
  r.own_us = 1000 * ms_since(t0) / calls;
  r.cv_solutions = cv_solutions / calls, r.own_solutions = own_solutions / calls;
  return r;
}

// Accuracy on exact (noise-free, double) projections: the best solution's rotation error per sample (of
// the first 1000), OpenCV's AP3P and dpod's.
std::pair<std::vector<double>, std::vector<double>> p3p_exact_errors(
    const SyntheticScene& s, const CvInput& in, const std::vector<std::array<int, 3>>& samples) {
  const Eigen::Matrix3d& K = s.K;
  const Eigen::Matrix3d Kinv = K.inverse();
  std::vector<double> cv_err, own_err;
  for (size_t k = 0; k < std::min<size_t>(samples.size(), 1000); ++k) {
    std::vector<cv::Point3d> o;
    std::vector<cv::Point2d> im;
    std::array<Eigen::Vector3d, 3> rays, pts;
    for (int j = 0; j < 3; ++j) {
      pts[j] = s.model[samples[k][j]].cast<double>();
      const Eigen::Vector3d pc = s.R * pts[j] + s.t;
      const Eigen::Vector2d px = (K * pc).hnormalized();
      o.emplace_back(pts[j].x(), pts[j].y(), pts[j].z());
      im.emplace_back(px.x(), px.y());
      rays[j] = (Kinv * px.homogeneous()).normalized();
    }
    std::vector<cv::Mat> rv, tv;
    double best = 180;
    const int n = cv::solveP3P(o, im, in.K, cv::noArray(), rv, tv, cv::SOLVEPNP_AP3P);
    for (int j = 0; j < n; ++j) {
      cv::Mat Rm;
      cv::Rodrigues(rv[j], Rm);
      Eigen::Matrix3d R;
      cv::cv2eigen(Rm, R);
      best = std::min(best, rotation_error_deg(R, s.R));
    }
    cv_err.push_back(best);
    std::array<PoseHypothesis, 4> sols;
    best = 180;
    const int m = solve_p3p(rays, pts, sols);
    for (int j = 0; j < m; ++j) best = std::min(best, rotation_error_deg(sols[j].R, s.R));
    own_err.push_back(best);
  }
  return {cv_err, own_err};
}

// Refinement on the inliers: ms per run and the rotation it ends at, OpenCV's and dpod's LM.
struct Refinement {
  std::vector<double> cv_ms, own_ms;
  Eigen::Matrix3d cv_R, own_R;
};

// From the same perturbed start (2 deg, 10 mm off), 20 iterations each.
Refinement time_refinement(const SyntheticScene& s, const CvInput& in, const std::vector<int>& good,
                           int repeats) {
  const Eigen::Matrix3d R0 = Eigen::AngleAxisd(2 * M_PI / 180, Eigen::Vector3d(1, 1, 0).normalized()) * s.R;
  const Eigen::Vector3d t0v = s.t + Eigen::Vector3d(4, -3, 10);
  std::vector<cv::Point3f> oi;
  std::vector<cv::Point2f> ii;
  std::vector<uint8_t> mask(s.outlier.size());
  for (int i : good) oi.push_back(in.object[i]), ii.push_back(in.image[i]), mask[i] = 1;
  Refinement r;
  for (int k = 0; k < repeats; ++k) {
    cv::Mat Rm, rvec, tvec;
    cv::eigen2cv(R0, Rm);
    cv::Rodrigues(Rm, rvec);
    tvec = (cv::Mat_<double>(3, 1) << t0v.x(), t0v.y(), t0v.z());
    auto t0 = Clock::now();
    cv::solvePnPRefineLM(oi, ii, in.K, cv::noArray(), rvec, tvec,
                         cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 20, FLT_EPSILON));
    r.cv_ms.push_back(ms_since(t0));
    cv::Rodrigues(rvec, Rm);
    cv::cv2eigen(Rm, r.cv_R);
    PoseHypothesis h{R0, t0v};
    t0 = Clock::now();
    refine_pose_lm(s.correspondences, mask, s.K, h, 20);
    r.own_ms.push_back(ms_since(t0));
    r.own_R = h.R;
  }
  return r;
}

// The pieces dpod implements itself, each against the OpenCV call it replaces, on the inliers of `s`.
nlohmann::json bench_components(const SyntheticScene& s, int repeats) {
  const CvInput in = to_cv(s);
  const std::vector<int> good = inlier_indices(s);
  const std::vector<std::array<int, 3>> samples = minimal_samples(good, 2000 * repeats / 10 + 100);
  const P3pSpeed p3p = time_p3p(s, in, samples);
  const auto [cv_err, own_err] = p3p_exact_errors(s, in, samples);
  const ErrorStats cv_acc = error_stats(cv_err), own_acc = error_stats(own_err);
  // Samples where no solution is within 1e-3 deg: near-degenerate triangles, where every P3P solver fails.
  auto missed = [](const std::vector<double>& e) {
    return 100.0 * std::count_if(e.begin(), e.end(), [](double v) { return v > 1e-3; }) / e.size();
  };
  const Refinement lm = time_refinement(s, in, good, repeats);
  std::printf("\ncomponents (%zu inliers of %zu):\n", good.size(), s.outlier.size());
  std::printf("  %-38s %9s %9s\n", "", "OpenCV", "dpod");
  std::printf("  %-38s %9.2f %9.2f   (solutions per call %.2f / %.2f)\n", "P3P per minimal sample, us",
              p3p.cv_us, p3p.own_us, p3p.cv_solutions, p3p.own_solutions);
  std::printf("  %-38s %8.1f%% %8.1f%%   (median rotation error %.0e / %.0e deg)\n",
              "P3P on exact data: samples missed", missed(cv_err), missed(own_err), cv_acc.median,
              own_acc.median);
  std::printf("  %-38s %9.3f %9.3f   (rotation error after: %.4f / %.4f deg)\n",
              "LM refinement on the inliers, ms", median(lm.cv_ms), median(lm.own_ms),
              rotation_error_deg(lm.cv_R, s.R), rotation_error_deg(lm.own_R, s.R));
  return {{"p3p_us", {{"opencv_ap3p", p3p.cv_us}, {"dpod", p3p.own_us}}},
          {"p3p_exact_missed_percent", {{"opencv_ap3p", missed(cv_err)}, {"dpod", missed(own_err)}}},
          {"p3p_exact_median_rotation_error_deg", {{"opencv_ap3p", cv_acc.median}, {"dpod", own_acc.median}}},
          {"refine_ms", {{"opencv_lm", median(lm.cv_ms)}, {"dpod", median(lm.own_ms)}}},
          {"inliers", good.size()}};
}

// The benchmark's settings, fixed but --repeats.
constexpr int kIterations = 150;
constexpr double kThreshold = 1.0, kNoise = 1.0, kOutliers = 0.3, kDiameter = 100, kDistance = 800;

struct Method {
  const char* name;
  int flags;  // -1: dpod; -2: dpod refining like OpenCV, once on the 1 px inliers (what the wider
              // refinement set buys)
};
const Method kMethods[] = {{"dpod (P3P + LM)", -1},
                           {"dpod, LM on 1px inliers", -2},
                           {"OpenCV AP3P", cv::SOLVEPNP_AP3P},
                           {"OpenCV EPnP", cv::SOLVEPNP_EPNP},
                           {"OpenCV ITERATIVE", cv::SOLVEPNP_ITERATIVE}};

void print_header(int repeats) {
  std::printf(
      "RANSAC-PnP: %d iterations, %.0f px threshold, %.0f%% outliers, %.0f px Gaussian noise per axis,\n"
      "LineMOD camera (fx 572), %.0f mm object at %.0f mm; %d scenes per size, median ms per pose.\n"
      "success = ADD < 10%% of the diameter; errors are medians over the scenes.\n\n",
      kIterations, kThreshold, 100 * kOutliers, kNoise, kDiameter, kDistance, repeats);
  std::printf("%7s  %-24s %9s %11s %10s %9s %10s\n", "points", "method", "ms/pose", "rot err deg", "t err mm",
              "success", "ms / dpod");
}

// One method on the scenes of one size: median time, errors, success rate; `dpod_ms` the dpod row's time.
Row bench_method(const Method& m, int n, const std::vector<SyntheticScene>& scenes,
                 const std::vector<CvInput>& cv_in, double dpod_ms) {
  RansacPnpOptions opt;
  opt.iterations = kIterations;
  opt.threshold_px = kThreshold;
  auto run = [&](size_t r) {
    if (m.flags < 0) {
      RansacPnpOptions o = opt;
      if (m.flags == -2) o.refine_threshold_factor = 1, o.refine_rounds = 1;
      const auto res = ransac_pnp(scenes[r].correspondences, scenes[r].K, o);
      return res ? Estimate{true, res->R, res->t} : Estimate{};
    }
    return run_opencv(cv_in[r], m.flags, kIterations, kThreshold);
  };
  run(0);  // warm-up: first-touch allocations and code
  std::vector<double> ms, rot, trans;
  int success = 0;
  for (size_t r = 0; r < scenes.size(); ++r) {
    const auto t0 = Clock::now();
    const Estimate e = run(r);
    ms.push_back(ms_since(t0));
    const SyntheticScene& s = scenes[r];
    if (!e.ok) {
      rot.push_back(180);
      trans.push_back(1e9);
      continue;
    }
    rot.push_back(rotation_error_deg(e.R, s.R));
    trans.push_back(translation_error_mm(e.t, s.t));
    success += correct_at(add_error(e.R, e.t, s.R, s.t, s.model), kDiameter);
  }
  const double t = median(ms);
  if (m.flags == -1) dpod_ms = t;
  return Row{n, m.name, t, median(rot), median(trans), 100.0 * success / double(scenes.size()), t / dpod_ms};
}

// Every method on `repeats` scenes of `n` points: a table row each, returned as JSON rows.
nlohmann::json bench_size(int n, const std::vector<SyntheticScene>& scenes) {
  std::vector<CvInput> cv_in;
  for (const auto& s : scenes) cv_in.push_back(to_cv(s));
  nlohmann::json rows = nlohmann::json::array();
  double dpod_ms = 0;
  for (const auto& m : kMethods) {
    const Row row = bench_method(m, n, scenes, cv_in, dpod_ms);
    if (m.flags == -1) dpod_ms = row.ms;
    std::printf("%7d  %-24s %9.3f %11.3f %10.2f %8.0f%% %9.1fx\n", n, row.method.c_str(), row.ms, row.rot_deg,
                row.trans_mm, row.success, row.ratio);
    rows.push_back({{"points", n},
                    {"method", m.name},
                    {"ms_per_pose", row.ms},
                    {"rotation_error_deg_median", row.rot_deg},
                    {"translation_error_mm_median", row.trans_mm},
                    {"success_percent", row.success},
                    {"ms_relative_to_dpod", row.ratio}});
  }
  std::fflush(stdout);
  return rows;
}

int bench_pnp(const dpod::cli::Args& a) {
  a.allow_only({"repeats", "json"});
  const int repeats = int(a.integer("repeats", 20));
  if (repeats < 1) throw dpod::cli::UsageError("--repeats must be at least 1");
  print_header(repeats);
  nlohmann::json rows = nlohmann::json::array();
  SyntheticScene component_scene;
  for (int n : {500, 2000, 10000}) {
    std::vector<SyntheticScene> scenes;
    for (int r = 0; r < repeats; ++r)
      scenes.push_back(
          make_synthetic_scene({n, kOutliers, kNoise, kDiameter, kDistance, uint64_t(1000 * n + r)}));
    if (n == 2000) component_scene = scenes.front();
    for (auto& row : bench_size(n, scenes)) rows.push_back(std::move(row));
  }
  nlohmann::json components = bench_components(component_scene, std::max(repeats, 5));
  if (a.has("json")) {
    const std::string path = a.required("json");
    std::ofstream f(path);
    if (!f) throw std::runtime_error("cannot write " + path);
    f << nlohmann::json{{"iterations", kIterations},     {"threshold_px", kThreshold}, {"noise_px", kNoise},
                        {"outlier_fraction", kOutliers}, {"scenes_per_size", repeats}, {"rows", rows},
                        {"components", components}}
             .dump(2)
      << "\n";
    std::printf("\nwrote %s\n", path.c_str());
  }
  return 0;
}

}  // namespace

DPOD_COMMAND("bench pnp", "[--repeats N] [--json FILE]", "RANSAC-PnP speed and accuracy against OpenCV",
             bench_pnp);
