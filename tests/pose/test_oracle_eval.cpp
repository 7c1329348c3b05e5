// The oracle evaluation on synthetic instances with known poses.
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "pose/oracle_eval.h"
#include "pose/synthetic.h"

using namespace dpod::pose;

namespace {
OracleInstance instance(int obj_id, int im_id, uint64_t seed, int points = 800) {
  SyntheticOptions o;
  o.points = points;
  o.noise_px = 0;
  o.outlier_fraction = 0;
  o.seed = seed;
  const SyntheticScene s = make_synthetic_scene(o);
  return {2, im_id, obj_id, s.K, s.R, s.t, s.correspondences};
}
}  // namespace

TEST(OracleEval, AggregatesPerObject) {
  std::map<int, ObjectModel> models;
  // ADD compares two poses of the evaluation points; any point set of the object's size serves here.
  const SyntheticScene shape = make_synthetic_scene({500, 0, 0, 100, 800, 99});
  models[1] = {100, false, shape.model};
  models[10] = {100, true, shape.model};
  std::vector<OracleInstance> in;
  for (int k = 0; k < 6; ++k) in.push_back(instance(1, k, 10 + k));
  for (int k = 0; k < 4; ++k) in.push_back(instance(10, k, 20 + k));
  in.push_back(instance(10, 9, 30, 3));  // three correspondences: no pose, counts as wrong

  OracleOptions opt;
  opt.noise_px = 1.0;
  opt.outlier_fraction = 0.3;
  const OracleReport rep = run_oracle_eval(in, models, opt);
  ASSERT_EQ(rep.instances.size(), in.size());
  ASSERT_EQ(rep.objects.size(), 2u);
  const ObjectSummary& a = rep.objects[0];
  const ObjectSummary& b = rep.objects[1];
  EXPECT_EQ(a.obj_id, 1);
  EXPECT_EQ(a.instances, 6);
  EXPECT_EQ(a.found, 6);
  EXPECT_DOUBLE_EQ(a.correct_percent, 100);
  EXPECT_LT(a.median_rotation_deg, 1.0);
  EXPECT_LT(a.median_translation_mm, 10.0);
  EXPECT_FALSE(a.symmetric);
  EXPECT_EQ(b.obj_id, 10);
  EXPECT_TRUE(b.symmetric);
  EXPECT_EQ(b.instances, 5);
  EXPECT_EQ(b.found, 4);
  EXPECT_DOUBLE_EQ(b.correct_percent, 80);
  EXPECT_EQ(rep.all.instances, 11);
  EXPECT_EQ(rep.all.correct, 10);
  EXPECT_FALSE(rep.instances.back().found);

  const std::string table = format_oracle_table(rep);
  EXPECT_NE(table.find("all"), std::string::npos);
  EXPECT_NE(table.find("30% outliers"), std::string::npos);
  const nlohmann::json j = oracle_report_json(rep, true);
  EXPECT_EQ(j["objects"].size(), 2u);
  EXPECT_EQ(j["objects"][1]["add_0.1d_percent"], 80.0);
  EXPECT_FALSE(j["instances"].back()["found"].get<bool>());
  EXPECT_FALSE(j["instances"].back().contains("rotation_deg"));
  EXPECT_EQ(j["instances"].size(), in.size());

  const std::vector<BopResult> bop = oracle_bop_results(rep);
  EXPECT_EQ(bop.size(), 10u);
  // Instances of one image share its total time.
  EXPECT_DOUBLE_EQ(bop[0].time_s, (rep.instances[0].ms + rep.instances[6].ms) / 1000);
}

TEST(OracleEval, ClearlyWrongPosesAreNotCorrect) {
  // A pose 20 mm from the ground truth must fail the 10 mm (10% of 100 mm) criterion.
  const SyntheticScene shape = make_synthetic_scene({500, 0, 0, 100, 800, 99});
  std::map<int, ObjectModel> models = {{1, {100, false, shape.model}}};
  std::vector<OracleInstance> in = {instance(1, 0, 5)};
  // Shift the ground truth the instance is scored against (not its correspondences) by 20 mm.
  in[0].t_gt += Eigen::Vector3d(20, 0, 0);
  const OracleReport rep = run_oracle_eval(in, models, {});
  ASSERT_TRUE(rep.instances[0].found);
  EXPECT_NEAR(rep.instances[0].add_mm, 20, 0.5);
  EXPECT_FALSE(rep.instances[0].correct);
  EXPECT_THROW(run_oracle_eval({instance(7, 0, 1)}, models, {}), std::invalid_argument);
}

TEST(OracleEval, PnpTimeAveragesOnlyInstancesThatRanPnp) {
  // Two instances timed at 4 and 2 ms, two without correspondences (a detector that found nothing, 0 ms):
  // the mean is 3 ms, not 1.5 ms.
  const SyntheticScene shape = make_synthetic_scene({500, 0, 0, 100, 800, 99});
  std::map<int, ObjectModel> models{{1, {100, false, shape.model}}};
  std::vector<OracleInstance> in;
  std::vector<InstanceResult> res;
  for (int k = 0; k < 4; ++k) {
    in.push_back(instance(1, k, 40 + k));
    InstanceResult r;
    r.obj_id = 1, r.im_id = k;
    r.correspondences = k < 2 ? 500 : 0;
    r.ms = k == 0 ? 4 : k == 1 ? 2 : 0;
    res.push_back(r);
  }
  const OracleReport rep = score_poses(res, in, models);
  EXPECT_EQ(rep.all.pnp_runs, 2);
  EXPECT_DOUBLE_EQ(rep.all.mean_ms, 3.0);
  EXPECT_EQ(oracle_report_json(rep)["all"]["pnp_runs"], 2);
  // The header names the source it is given.
  EXPECT_EQ(format_oracle_table(rep, "detector correspondences").rfind("detector correspondences:", 0), 0u);
  EXPECT_EQ(format_oracle_table(rep).rfind("oracle correspondences:", 0), 0u);
}
