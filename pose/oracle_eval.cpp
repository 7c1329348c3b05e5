#include "pose/oracle_eval.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include "pose/kdtree.h"
#include "pose/metrics.h"
#include "pose/synthetic.h"

namespace dpod::pose {
namespace {

ObjectSummary summarise(int obj_id, bool symmetric, const std::vector<const InstanceResult*>& rs) {
  ObjectSummary s;
  s.obj_id = obj_id;
  s.symmetric = symmetric;
  s.instances = int(rs.size());
  std::vector<double> rot, trans, add;
  double ms = 0;
  for (const InstanceResult* r : rs) {
    if (r->correspondences >= 4) ms += r->ms, ++s.pnp_runs;
    if (!r->found) continue;
    ++s.found;
    s.correct += r->correct;
    rot.push_back(r->rotation_deg);
    trans.push_back(r->translation_mm);
    add.push_back(r->add_mm);
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  s.correct_percent = s.instances ? 100.0 * s.correct / s.instances : 0;
  s.median_rotation_deg = rot.empty() ? nan : error_stats(rot).median;
  s.median_translation_mm = trans.empty() ? nan : error_stats(trans).median;
  s.median_add_mm = add.empty() ? nan : error_stats(add).median;
  s.mean_ms = s.pnp_runs ? ms / s.pnp_runs : 0;
  return s;
}

nlohmann::json summary_json(const ObjectSummary& s) {
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  return {{"obj_id", s.obj_id},
          {"symmetric", s.symmetric},
          {"instances", s.instances},
          {"found", s.found},
          {"correct", s.correct},
          {"add_0.1d_percent", s.correct_percent},
          {"median_rotation_deg", num(s.median_rotation_deg)},
          {"median_translation_mm", num(s.median_translation_mm)},
          {"median_add_mm", num(s.median_add_mm)},
          {"pnp_runs", s.pnp_runs},
          {"mean_pnp_ms", s.mean_ms}};
}

}  // namespace

ObjectModel make_object_model(const ModelInfo& info, std::vector<Eigen::Vector3f> points) {
  return {info.diameter, info.symmetric(), std::move(points)};
}

OracleReport run_oracle_eval(const std::vector<OracleInstance>& instances,
                             const std::map<int, ObjectModel>& models, const OracleOptions& opt) {
  std::vector<InstanceResult> results;
  for (size_t k = 0; k < instances.size(); ++k) {
    const OracleInstance& in = instances[k];
    if (!models.count(in.obj_id))
      throw std::invalid_argument("oracle evaluation: no model for obj_id " + std::to_string(in.obj_id));
    Correspondences c = in.correspondences;
    if (opt.noise_px > 0 || opt.outlier_fraction > 0)
      perturb_correspondences(c, opt.noise_px, opt.outlier_fraction, opt.seed * 1000003 + k);

    InstanceResult r;
    r.scene_id = in.scene_id;
    r.im_id = in.im_id;
    r.obj_id = in.obj_id;
    r.correspondences = int(c.size());
    const auto t0 = std::chrono::steady_clock::now();
    const std::optional<PnpResult> pnp = ransac_pnp(c, in.K, opt.ransac);
    r.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (pnp) {
      r.found = true;
      r.R = pnp->R;
      r.t = pnp->t;
      r.confidence = pnp->confidence;
    }
    results.push_back(r);
  }
  return score_poses(std::move(results), instances, models, opt);
}

OracleReport score_poses(std::vector<InstanceResult> results, const std::vector<OracleInstance>& instances,
                         const std::map<int, ObjectModel>& models, const OracleOptions& opt) {
  if (results.size() != instances.size())
    throw std::invalid_argument("score_poses: one result per instance");
  OracleReport report;
  report.options = opt;
  std::map<int, KdTree3> trees;  // ADD-S trees, built once per symmetric object
  for (const auto& [id, m] : models)
    if (m.symmetric) trees.emplace(id, KdTree3(m.points));
  for (size_t k = 0; k < results.size(); ++k) {
    const OracleInstance& in = instances[k];
    InstanceResult& r = results[k];
    const auto model = models.find(in.obj_id);
    if (model == models.end())
      throw std::invalid_argument("oracle evaluation: no model for obj_id " + std::to_string(in.obj_id));
    const double nan = std::numeric_limits<double>::quiet_NaN();
    r.add_mm = r.rotation_deg = r.translation_mm = nan;
    r.correct = false;
    if (r.found) {
      const ObjectModel& m = model->second;
      r.add_mm = m.symmetric ? adds_error(r.R, r.t, in.R_gt, in.t_gt, m.points, trees.at(in.obj_id))
                             : add_error(r.R, r.t, in.R_gt, in.t_gt, m.points);
      r.rotation_deg = rotation_error_deg(r.R, in.R_gt);
      r.translation_mm = translation_error_mm(r.t, in.t_gt);
      r.correct = correct_at(r.add_mm, m.diameter, opt.correct_fraction);
    }
  }
  report.instances = std::move(results);

  std::map<int, std::vector<const InstanceResult*>> by_object;
  std::vector<const InstanceResult*> all;
  for (const auto& r : report.instances) by_object[r.obj_id].push_back(&r), all.push_back(&r);
  for (const auto& [id, rs] : by_object) report.objects.push_back(summarise(id, models.at(id).symmetric, rs));
  report.all = summarise(0, false, all);
  return report;
}

std::string format_oracle_table(const OracleReport& report, const std::string& source) {
  std::string out;
  char line[512];
  std::snprintf(line, sizeof line,
                "%s: %.2f px noise, %.0f%% outliers, %d RANSAC iterations, %.2f px threshold\n",
                source.c_str(), report.options.noise_px, 100 * report.options.outlier_fraction,
                report.options.ransac.iterations, report.options.ransac.threshold_px);
  out += line;
  std::snprintf(line, sizeof line, "%8s %4s %9s %6s %12s %11s %10s %10s %8s\n", "object", "sym", "instances",
                "found", "ADD(-S)<0.1d", "rot deg", "t mm", "ADD mm", "PnP ms");
  out += line;
  auto row = [&](const ObjectSummary& s, const std::string& name) {
    std::snprintf(line, sizeof line, "%8s %4s %9d %6d %11.1f%% %11.3f %10.2f %10.2f %8.3f\n", name.c_str(),
                  s.obj_id == 0 ? "" : (s.symmetric ? "yes" : "no"), s.instances, s.found, s.correct_percent,
                  s.median_rotation_deg, s.median_translation_mm, s.median_add_mm, s.mean_ms);
    out += line;
  };
  for (const auto& s : report.objects) row(s, std::to_string(s.obj_id));
  row(report.all, "all");
  out +=
      "(rot, t and ADD: medians over the instances with a pose; ADD-S for symmetric objects; PnP ms: mean "
      "over the instances with >= 4 correspondences)\n";
  return out;
}

nlohmann::json oracle_report_json(const OracleReport& report, bool with_instances) {
  const OracleOptions& o = report.options;
  nlohmann::json j = {{"noise_px", o.noise_px},
                      {"outlier_fraction", o.outlier_fraction},
                      {"seed", o.seed},
                      {"correct_fraction", o.correct_fraction},
                      {"ransac_iterations", o.ransac.iterations},
                      {"ransac_threshold_px", o.ransac.threshold_px},
                      {"objects", nlohmann::json::array()},
                      {"all", summary_json(report.all)}};
  for (const auto& s : report.objects) j["objects"].push_back(summary_json(s));
  if (with_instances) {
    j["instances"] = nlohmann::json::array();
    for (const auto& r : report.instances) {
      nlohmann::json i = {{"scene_id", r.scene_id},
                          {"im_id", r.im_id},
                          {"obj_id", r.obj_id},
                          {"found", r.found},
                          {"correct", r.correct},
                          {"correspondences", r.correspondences},
                          {"ms", r.ms}};
      if (r.found) {
        i["add_mm"] = r.add_mm;
        i["rotation_deg"] = r.rotation_deg;
        i["translation_mm"] = r.translation_mm;
        i["confidence"] = r.confidence;
      }
      j["instances"].push_back(i);
    }
  }
  return j;
}

std::vector<BopResult> oracle_bop_results(const OracleReport& report) {
  // BOP's time is per image and must be equal for all estimates of an image: the image's total PnP time.
  std::map<std::pair<int, int>, double> image_ms;
  for (const auto& r : report.instances) image_ms[{r.scene_id, r.im_id}] += r.ms;
  std::vector<BopResult> out;
  for (const auto& r : report.instances)
    if (r.found)
      out.push_back(
          {r.scene_id, r.im_id, r.obj_id, r.confidence, r.R, r.t, image_ms[{r.scene_id, r.im_id}] / 1000});
  return out;
}

}  // namespace dpod::pose
