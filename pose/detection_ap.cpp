#include "pose/detection_ap.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

namespace dpod::pose {

double box_iou(const cv::Rect& a, const cv::Rect& b) {
  if (a.width <= 0 || a.height <= 0 || b.width <= 0 || b.height <= 0) return 0;
  const double inter = double((a & b).area());
  return inter / (double(a.area()) + double(b.area()) - inter);
}

double average_precision(const std::vector<bool>& tp, int positives) {
  if (tp.empty() || positives <= 0) return 0;
  // Recall and precision after each detection, framed by recall 0 and 1 at precision 0 (voc_ap).
  std::vector<double> rec{0}, prec{0};
  int hits = 0;
  for (size_t k = 0; k < tp.size(); ++k) {
    hits += tp[k];
    rec.push_back(double(hits) / positives);
    prec.push_back(double(hits) / double(k + 1));
  }
  rec.push_back(1), prec.push_back(0);
  // The interpolated precision at recall r is the best precision at any recall >= r.
  for (size_t i = prec.size() - 1; i > 0; --i) prec[i - 1] = std::max(prec[i - 1], prec[i]);
  double ap = 0;
  for (size_t i = 1; i < rec.size(); ++i) ap += (rec[i] - rec[i - 1]) * prec[i];
  return ap;
}

DetectionApReport detection_ap(const std::vector<GtBox>& gts, const std::vector<ScoredBox>& detections,
                               double iou_threshold) {
  DetectionApReport report;
  report.iou_threshold = iou_threshold;
  std::map<int, ObjectAp> objects;
  for (const GtBox& g : gts) {
    objects[g.obj_id].obj_id = g.obj_id;
    objects[g.obj_id].gts += !g.ignore;
  }
  for (const ScoredBox& d : detections) objects[d.obj_id].obj_id = d.obj_id;

  std::vector<size_t> order(detections.size());
  std::iota(order.begin(), order.end(), size_t(0));
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return detections[a].score > detections[b].score; });
  std::vector<uint8_t> taken(gts.size(), 0);
  std::map<int, std::vector<bool>> ranked;  // per object: true positive or not, in score order
  for (size_t k : order) {
    const ScoredBox& d = detections[k];
    ObjectAp& o = objects[d.obj_id];
    ++o.detections;
    double best = -1, best_ignored = -1;
    size_t match = gts.size();
    for (size_t g = 0; g < gts.size(); ++g) {
      if (gts[g].image != d.image || gts[g].obj_id != d.obj_id) continue;
      const double iou = box_iou(d.box, gts[g].box);
      if (gts[g].ignore)
        best_ignored = std::max(best_ignored, iou);
      else if (!taken[g] && iou > best)
        best = iou, match = g;
    }
    if (match < gts.size() && best >= iou_threshold) {
      taken[match] = 1;
      ++o.true_positives;
      ranked[d.obj_id].push_back(true);
    } else if (best_ignored >= iou_threshold) {
      ++o.ignored;  // left out of the ranking: neither precision nor recall sees it
    } else {
      ++o.false_positives;
      ranked[d.obj_id].push_back(false);
    }
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  double sum = 0;
  int n = 0;
  for (auto& [id, o] : objects) {
    o.ap = o.gts > 0 ? average_precision(ranked[id], o.gts) : nan;
    if (o.gts > 0) sum += o.ap, ++n;
    report.objects.push_back(o);
  }
  report.mean_ap = n > 0 ? sum / n : nan;
  return report;
}

nlohmann::json detection_ap_json(const DetectionApReport& r) {
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  nlohmann::json j = {{"iou_threshold", r.iou_threshold}, {"mean_ap", num(r.mean_ap)}, {"objects", {}}};
  j["objects"] = nlohmann::json::array();
  for (const ObjectAp& o : r.objects)
    j["objects"].push_back({{"obj_id", o.obj_id},
                            {"gt_boxes", o.gts},
                            {"detections", o.detections},
                            {"true_positives", o.true_positives},
                            {"false_positives", o.false_positives},
                            {"ignored", o.ignored},
                            {"ap", num(o.ap)}});
  return j;
}

}  // namespace dpod::pose
