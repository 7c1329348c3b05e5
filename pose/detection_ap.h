// Detection average precision as in the DPOD paper's detection table (there with the inlier ratio as the
// score): per object, every detection of every image is matched to the ground-truth boxes of that object in
// its image by 2D box IoU, greedily in order of decreasing score; AP is the area under the precision-recall
// curve with PASCAL VOC's all-point interpolation (precision made non-increasing from the right, summed
// over the recall steps; VOC 2010+ devkit, voc_ap). Pure functions of boxes and scores, no images.
//
// Matching: a detection goes to the still unmatched, not ignored GT box of its image and object with the
// largest IoU, when that IoU is >= iou_threshold (true positive); each GT box is matched at most once, so a
// second detection of the same instance is a false positive (a duplicate). A detection with no such GT but
// IoU >= iou_threshold with an ignored GT box (an instance left out of the evaluation, e.g. below the
// visibility threshold, VOC's "difficult") counts neither way. Ties in score keep the input order.
#pragma once
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core/types.hpp>
#include <string>
#include <vector>

namespace dpod::pose {

// Boxes are cv::Rect (x, y, width, height) in image pixels; the area is width * height, as BOP's bboxes.
double box_iou(const cv::Rect& a, const cv::Rect& b);  // 0 when either box is empty

struct GtBox {
  int image = 0;  // any id that is equal for the boxes and detections of one image
  int obj_id = 0;
  cv::Rect box;
  bool ignore = false;
};

struct ScoredBox {
  int image = 0;
  int obj_id = 0;
  cv::Rect box;
  double score = 0;
};

struct ObjectAp {
  int obj_id = 0;
  int gts = 0;         // GT boxes not ignored: the recall's denominator
  int detections = 0;  // of this object, ignored ones included
  int true_positives = 0, false_positives = 0, ignored = 0;
  double ap = 0;  // NaN when the object has no GT box (AP undefined); 0 with GT boxes but no detection
};

struct DetectionApReport {
  double iou_threshold = 0.5;
  std::vector<ObjectAp> objects;  // by obj_id: every object with a GT box or a detection
  double mean_ap = 0;             // over the objects with a GT box; NaN when there is none
};

// The all-point interpolated AP of one ranked list: tp[k] says whether the k-th detection (decreasing
// score) is a true positive, `positives` is the number of GT boxes. 0 without detections or positives.
double average_precision(const std::vector<bool>& tp, int positives);

DetectionApReport detection_ap(const std::vector<GtBox>& gts, const std::vector<ScoredBox>& detections,
                               double iou_threshold = 0.5);

nlohmann::json detection_ap_json(const DetectionApReport& report);

}  // namespace dpod::pose
